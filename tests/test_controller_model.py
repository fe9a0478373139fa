"""The controller as data: ControllerModel (immutable) and ControllerState (copyable), the
pure functions torque / update over them, the object CartesianESController as a thin
layer over the same functions, the law's compiled kernels against their numpy twins, and
the controller defaults written once (control.spec.DEFAULTS)."""

import dataclasses
import inspect

import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
from es_impedance.control import ControllerModel, ControllerState, goal_motion, law, law_kernel, terms_at, torque, update
from es_impedance.control.controller import CartesianESController, JointLimitTerm, PostureTerm
from es_impedance.control.spec import DEFAULTS, NO_RATE_LIMITS, ControllerSpec
from es_impedance.robots import load_robot

DT = 1e-3


@pytest.fixture(scope="module")
def arm():
    return load_robot("yumi_right")


def policy(seed=0):
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed, eta_init=80.0, eta_bounds=(1e-3, 1e4), d_min=5.0)
    pi.set_params(pi.get_params() + 0.3 * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def states(arm, n, seed=0):
    rng = np.random.default_rng(seed)
    q = np.clip(arm.q_home + rng.normal(scale=0.3, size=(n, arm.nq)), arm.lower, arm.upper)
    return q, rng.normal(scale=0.5, size=(n, arm.nq))


# ---------------------------------------------------------------------- model and state
def test_the_model_is_immutable_and_a_setting_gives_a_new_model(arm):
    c = CartesianESController(arm, policy())
    m = c.model
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.rot_stiffness = 1.0
    c.rot_stiffness = 2.0  # the object's attribute: a new model, the old one unchanged
    assert c.model is not m and c.model.rot_stiffness == 2.0 and m.rot_stiffness == DEFAULTS.rot_stiffness


def test_pure_torque_equals_the_object_and_leaves_the_state(arm):
    pi = policy()
    c = CartesianESController(arm, pi, posture=PostureTerm(1.0), joint_limits=JointLimitTerm(0.2, 5.0))
    model, state = c.model, c.state.copy()
    before = state.copy()
    for q, qd in zip(*states(arm, 10)):
        assert np.array_equal(torque(model, state, q, qd), c.torque(q, qd))
        assert np.array_equal(terms_at(model, state, q, qd).tau, c.terms(q, qd).tau)
    assert np.array_equal(state.aux, before.aux) and np.array_equal(state.motion, before.motion)
    other = CartesianESController.from_model(model, state.copy())  # a second object over the same model
    q, qd = states(arm, 1, seed=5)
    assert np.array_equal(other.torque(q[0], qd[0]), c.torque(q[0], qd[0])) and other.model is c.model


@pytest.mark.parametrize("reference", [False, True])
def test_pure_update_returns_a_new_state_and_equals_the_object(arm, reference):
    """A chain of pure updates (each returning the next state) gives the object's torques,
    goals and tank bit for bit; the states it was given, and their tanks, never change.
    ``reference``: the numpy twin (a policy the kernel does not serve) on both sides."""
    pi = policy()
    kw = dict(tank=es.EnergyTank(0.5, 0.3), max_goal_speed=0.4, max_goal_angular_speed=2.0, feedforward=True)
    c = CartesianESController(arm, pi, **kw)
    if reference:
        c.policy = _NumpyOnly(pi)  # the object and the model see the same numpy-only policy
    model, state = c.model, c.state.copy()
    rng = np.random.default_rng(1)
    p0, R0 = c.goal_position.copy(), c.goal_rotation.copy()
    for k, (q, qd) in enumerate(zip(*states(arm, 60, seed=2))):
        if k % 15 == 0:
            p, R = p0 + rng.uniform(-0.03, 0.03, 3), pin.exp3(rng.normal(scale=0.3, size=3)) @ R0
            c.set_goal(p, R)
            goal_motion.set_goal(model, state, p, R)
        if k == 20:
            c.set_stiffness_scale(1.8)
            goal_motion.set_stiffness_scale(model, state, 1.8)
        old = state.copy()
        tau, new = update(model, state, q, qd, DT)
        assert np.array_equal(tau, c.update(q, qd, DT)), f"step {k}"
        assert np.array_equal(state.motion, old.motion) and np.array_equal(state.tank_array, old.tank_array)
        assert np.array_equal(state.goal_position, old.goal_position)
        state = new
        assert np.array_equal(state.goal_position, c.goal_position) and np.array_equal(state.tank_array, c.tank.array)
        assert state.last_update == c.last_update
    assert c.tank.withdrawn > 0 and 0 < c.stiffness_scale  # the schedule did move the goal through the tank


class _NumpyOnly:
    """A dim-3 policy the compiled kernels do not serve (the numpy twins run)."""

    def __init__(self, pi):
        self._pi = pi
        self.dim = 3

    def __getattr__(self, name):
        return getattr(self._pi, name)


def test_state_copy_is_independent_and_restore_keeps_the_tank_object(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(1.0, 0.5), max_goal_speed=0.2)
    tank = c.tank
    snap = c.snapshot()
    assert snap.tank is not tank and snap.tank.energy == tank.energy
    c.set_goal(c.goal_position + [0.0, 0.05, 0.0])
    q, qd = arm.q_home, np.zeros(arm.nq)
    for _ in range(50):
        c.update(q, qd, DT)
    assert tank.energy < snap.tank.energy and not np.array_equal(c.goal_position, snap.goal_position)
    c.restore(snap)
    assert c.tank is tank and tank.energy == snap.tank.energy
    assert np.array_equal(c.goal_position, snap.goal_position) and np.array_equal(c.state.motion, snap.motion)


def test_the_spec_builds_the_model_and_state_the_controller_has(arm):
    spec = ControllerSpec(robot="yumi_right", rot_stiffness=3.0, joint_damping=0.2,
                          options={"tank": {"capacity": 2.0}, "max_goal_speed": 0.3})
    pi = policy()
    model, state = spec.build_model(pi, robot=arm)
    c = spec.build(pi, robot=arm)
    for f in ("rot_stiffness", "gravity_compensation", "max_goal_speed", "max_goal_angular_speed", "feedforward",
              "moves_gradually", "reach"):
        assert getattr(model, f) == getattr(c.model, f), f
    assert np.array_equal(model.joint_damping, c.model.joint_damping)
    assert np.array_equal(model.rot_damping, c.model.rot_damping)
    assert np.array_equal(state.goal_position, c.goal_position) and state.tank.capacity == c.tank.capacity == 2.0
    q, qd = states(arm, 1)
    assert np.array_equal(torque(model, state, q[0], qd[0]), c.torque(q[0], qd[0]))


def test_controller_defaults_are_written_once():
    """Every place that has a controller default reads control.spec.DEFAULTS: the spec's
    fields, the controller's and the model builder's arguments, the optional terms, the
    tank and the peg task. Fails when one of them carries its own number again."""
    from es_impedance.envs.peg_scene import PegConfig

    spec = ControllerSpec()
    sig_c = inspect.signature(CartesianESController.__init__).parameters
    sig_m = inspect.signature(ControllerModel.build).parameters
    for name in ("rot_stiffness", "gravity_compensation"):
        d = getattr(DEFAULTS, name)
        assert getattr(spec, name) == d and sig_c[name].default == d and sig_m[name].default == d, name
    # joint damping and the rate: None in the signatures, derived from DEFAULTS (the
    # nominal joint damping, reduced only on joints too light for it at the rate)
    assert spec.joint_damping is None and sig_c["joint_damping"].default is None
    assert sig_m["joint_damping"].default is None and spec.rate == DEFAULTS.rate
    assert sig_c["rate"].default is None and sig_m["rate"].default is None
    yumi = CartesianESController(es.load_robot("yumi_right"), policy())
    assert np.all(yumi.joint_damping == DEFAULTS.joint_damping) and yumi.rate == DEFAULTS.rate
    assert PegConfig.__dataclass_fields__["rot_stiffness"].default == DEFAULTS.rot_stiffness
    assert PegConfig.__dataclass_fields__["joint_damping"].default == DEFAULTS.joint_damping
    assert PostureTerm().stiffness == DEFAULTS.posture_stiffness
    assert JointLimitTerm() == JointLimitTerm(DEFAULTS.joint_limit_margin, DEFAULTS.joint_limit_stiffness)
    assert es.EnergyTank(1.0).fill_fraction == DEFAULTS.tank_fill_fraction
    spec_terms = ControllerSpec(posture={}, joint_limits={})
    assert spec_terms.posture["stiffness"] == DEFAULTS.posture_stiffness
    assert spec_terms.joint_limits == {"margin": DEFAULTS.joint_limit_margin, "stiffness": DEFAULTS.joint_limit_stiffness}


def test_tank_default_speeds_come_from_the_defaults(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(1.0))
    assert (c.max_goal_speed, c.max_goal_angular_speed) == (DEFAULTS.max_goal_speed, DEFAULTS.max_goal_angular_speed)
    plain = CartesianESController(arm, policy())  # no tank: the same limits
    assert (plain.max_goal_speed, plain.max_goal_angular_speed, plain.max_stiffness_rate) == (
        DEFAULTS.max_goal_speed, DEFAULTS.max_goal_angular_speed, DEFAULTS.max_stiffness_rate) and plain.moves_gradually
    free = CartesianESController(arm, policy(), **NO_RATE_LIMITS)
    assert free.max_goal_speed == np.inf and not free.moves_gradually


# ---------------------------------------------------------------------- compiled kernels vs numpy twins
def test_law_torque_kernel_equals_its_numpy_twin(arm):
    """law_torque (compiled law_rows) against law_torque_reference (numpy, written from
    the formula), batched, with and without the goal's angular velocity; the rotation
    error and potential likewise. Fails when any term of either form is changed."""
    rng = np.random.default_rng(4)
    q, qd = states(arm, 40, seed=4)
    kin = law.tool_kinematics(arm.pin_model, arm.pin_model.createData(), arm.tool_frame_id, q, qd)
    u = rng.normal(scale=5.0, size=(40, 3))
    goal_R = pin.exp3(rng.normal(size=3))
    Drot = np.diag([0.7, 0.9, 1.1]) + 0.1
    Dq = rng.uniform(0.05, 0.3, arm.nq)
    for w_ref in (None, rng.normal(size=(40, 3))):
        tau_k, m_k = law.law_torque(kin, qd, u, goal_R, 3.0, Drot, Dq, w_ref=w_ref)
        tau_n, m_n = law.law_torque_reference(kin, qd, u, goal_R, 3.0, Drot, Dq, w_ref=w_ref)
        assert np.allclose(tau_k, tau_n, rtol=1e-12, atol=1e-12) and np.allclose(m_k, m_n, rtol=1e-12, atol=1e-12)
    assert np.allclose(law.rotation_error(kin.R, goal_R), law.rotation_error_reference(kin.R, goal_R), atol=1e-15)
    V_numpy = law.rotation_potential(kin.R, goal_R, 3.0)
    V_compiled = np.array([law_kernel.rotation_potential(R, goal_R, 3.0) for R in kin.R])
    assert np.allclose(V_numpy, V_compiled, rtol=1e-13, atol=1e-15)
    # V_rot = k (1 - cos theta): the potential is what its docstring says
    cos = 0.5 * (np.einsum("nij,ij->n", kin.R, goal_R) - 1.0)
    assert np.allclose(V_numpy, 3.0 * (1.0 - cos), atol=1e-12)


def test_the_numpy_twin_refuses_a_non_finite_torque(arm):
    q, qd = states(arm, 1)
    kin = law.tool_kinematics(arm.pin_model, arm.pin_model.createData(), arm.tool_frame_id, q[0], qd[0])
    with pytest.raises(es.NonFiniteOutputError, match="non-finite"):
        law.law_torque_reference(kin, qd[0], np.array([np.inf, 0.0, 0.0]), np.eye(3), 1.0, 1.0, np.ones(arm.nq))


# ---------------------------------------------------------------------- one closed loop
def test_simulate_with_update_is_simulate_tracking(arm):
    """simulate_tracking is simulate(step="update") seen as a TrackingRun: the same
    ledger, goals and tank levels; a schedule with step="torque" is refused."""
    from es_impedance.closedloop.simulate import simulate
    from es_impedance.closedloop.tracking import simulate_tracking

    pi = policy()
    p0 = arm.forward_kinematics(arm.q_home)[0]
    goal = lambda t: p0 + [0.0, 0.05 * t, 0.0]  # noqa: E731
    runs = []
    for via in ("simulate", "tracking"):
        c = CartesianESController(arm, pi, tank=es.EnergyTank(2.0, 1.0), max_goal_speed=0.2, feedforward=True)
        if via == "simulate":
            runs.append(simulate(c, arm.q_home, duration=0.2, goal=goal, error_estimate=None,
                                 integrator="implicitfast"))
        else:
            runs.append(simulate_tracking(c, arm.q_home, goal, duration=0.2, error_estimate=None))
    a, b = runs
    assert a.step == "update"
    for name in ("ledger", "goal_position", "target_position", "tank_energy", "tool_position", "dissipated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.max_goal_speed == b.max_goal_speed > 0.0 and np.ptp(a.goal_position[:, 1]) > 0.005
    with pytest.raises(es.InvalidInputError, match="step"):
        simulate(c, arm.q_home, duration=0.1, goal=goal, step="torque")
