"""CartesianESController: the law's terms, compiled path vs numpy reference, the
rotational potential, storage, optional terms (gradient or not), bad input."""

import warnings

import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController, JointLimitTerm, PostureTerm, rotation_error
from es_impedance.control.spec import DEFAULTS, NO_RATE_LIMITS
from es_impedance.exceptions import PendingTargetWarning
from es_impedance.robots import load_robot


@pytest.fixture(scope="module")
def arm():
    return load_robot("yumi_right")


def policy(seed=0, scale=0.3):
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
    pi.set_params(pi.get_params() + scale * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def random_states(arm, n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.lower, arm.upper, size=(n, arm.nq))
    qd = rng.normal(scale=0.5, size=(n, arm.nq))
    return q, qd


@pytest.mark.parametrize("name", ["yumi_right", "yumi_left"])
@pytest.mark.parametrize("extras", [False, True])
def test_fast_path_matches_reference(name, extras):
    arm = load_robot(name)
    kw = {}
    if extras:
        kw = {"posture": PostureTerm(2.0), "joint_limits": JointLimitTerm(0.2, 5.0), "torque_limits": "robot"}
    c = CartesianESController(arm, policy(), **kw)
    for q, qd in zip(*random_states(arm, 50)):
        assert np.allclose(c.torque(q, qd), c.torque_reference(q, qd), rtol=1e-12, atol=1e-12)


def test_terms_sum_to_torque_and_match_definitions(arm):
    c = CartesianESController(arm, policy(), posture=PostureTerm(1.0), joint_limits=JointLimitTerm())
    q, qd = random_states(arm, 1, seed=3)
    q, qd = q[0], qd[0]
    t = c.terms(q, qd)
    total = t.gravity + t.translational + t.rotational + t.joint_damping + t.posture + t.joint_limits
    assert np.allclose(t.tau, total) and np.allclose(t.tau, c.torque(q, qd))
    J = arm.jacobian(q)
    p, R = arm.forward_kinematics(q)
    assert np.allclose(t.x, p - c.goal_position) and np.allclose(t.xdot, J[:3] @ qd)
    assert np.allclose(t.u, c.policy.action(t.x, t.xdot))
    assert np.allclose(t.gravity, arm.gravity(q))
    assert np.allclose(t.joint_damping, -c.joint_damping * qd)


def test_goal_is_an_equilibrium_with_gravity_held(arm):
    c = CartesianESController(arm, policy())
    q = arm.q_home
    tau = c.torque(q, np.zeros(7))
    assert np.allclose(tau, arm.gravity(q), atol=1e-12)
    assert c.storage(q, np.zeros(7)) == pytest.approx(0.0, abs=1e-14)


def test_rotational_moment_is_minus_gradient_of_trace_potential(arm):
    c = CartesianESController(arm, policy(), rot_stiffness=3.0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        R = pin.exp3(rng.normal(size=3))
        a = rotation_error(R, c.goal_rotation)
        m_spring = -c.rot_stiffness * a
        w = rng.normal(size=3)
        h = 1e-6
        dV = (c.rotational_potential(pin.exp3(h * w) @ R) - c.rotational_potential(pin.exp3(-h * w) @ R)) / (2 * h)
        assert dV == pytest.approx(-(w @ m_spring), rel=1e-6, abs=1e-9)  # dV_rot/dt = -w . m


def test_rotation_law_is_continuous_at_half_turn(arm):
    """The trace potential's moment is smooth; a quaternion hemisphere flip would jump."""
    c = CartesianESController(arm, policy())
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    m = []
    for angle in (np.pi - 1e-6, np.pi + 1e-6):
        R = pin.exp3(angle * axis) @ c.goal_rotation
        m.append(-c.rot_stiffness * rotation_error(R, c.goal_rotation))
    assert np.linalg.norm(m[0] - m[1]) < 1e-5


def test_storage_is_potential_plus_kinetic(arm):
    c = CartesianESController(arm, policy())
    q, qd = random_states(arm, 1, seed=5)
    M = arm.mass_matrix(q[0])
    assert c.storage(q[0], qd[0]) == pytest.approx(c.potential_energy(q[0]) + 0.5 * qd[0] @ M @ qd[0])


def _fd_gradient(f, q, h=1e-6):
    g = np.zeros_like(q)
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = h
        g[i] = (f(q + e) - f(q - e)) / (2 * h)
    return g


def test_conservative_part_is_minus_gradient_of_controller_potential(arm):
    """Without damping and gravity, tau = -dV/dq for the posture and joint-limit terms too
    (they keep passivity); the projected posture term is not a gradient (breaks it)."""
    pi = policy()
    kw = dict(posture=PostureTerm(2.0), joint_limits=JointLimitTerm(0.3, 8.0))
    c = CartesianESController(arm, pi, **kw)
    q = np.clip(arm.q_home + np.array([0.4, -0.3, 0.5, 0.2, -0.6, 0.3, 0.9]), arm.lower + 0.05, arm.upper - 0.05)
    q[1] = arm.upper[1] - 0.1  # inside a limit margin
    t = c.terms(q, np.zeros(7))
    conservative = t.tau - t.gravity
    assert np.allclose(conservative, -_fd_gradient(c.potential_energy, q), rtol=1e-5, atol=1e-6)
    cp = CartesianESController(arm, pi, posture=PostureTerm(2.0, projected=True))
    tp = cp.terms(q, np.zeros(7))
    assert not np.allclose(tp.tau - tp.gravity, -_fd_gradient(cp.potential_energy, q), rtol=1e-3, atol=1e-3)
    assert cp.passivity_facts()["posture"] is False and c.passivity_facts()["posture"] is True


def test_torque_limits_clip_and_report(arm):
    c = CartesianESController(arm, policy(), torque_limits=([-1.0] * 7, [1.0] * 7))
    q, qd = random_states(arm, 1, seed=2)
    t = c.terms(q[0], qd[0] * 20)
    assert np.all(np.abs(t.tau) <= 1.0) and t.saturated.any()
    assert np.array_equal(t.saturated, np.abs(t.tau_unsaturated) > 1.0)


def test_goal_settable_at_run_time(arm):
    c = CartesianESController(arm, policy(), **NO_RATE_LIMITS)
    q = arm.q_home
    tau0 = c.torque(q, np.zeros(7))
    c.set_goal(c.goal_position + [0.0, 0.0, 0.05])
    tau1 = c.torque(q, np.zeros(7))
    assert not np.allclose(tau0, tau1)
    t = c.terms(q, np.zeros(7))
    assert np.allclose(t.x, [0, 0, -0.05])


def test_by_default_goal_and_stiffness_move_at_their_rate_limits(arm):
    """The defaults: set_goal / set_stiffness_scale set targets that update(q, qdot, dt)
    approaches at DEFAULTS.max_goal_speed (m/s) and max_stiffness_rate (1/s); torque()
    holds the current goal and warns once that a target is pending. Fails when the default
    jumps again or a limit is exceeded."""
    c = CartesianESController(arm, policy())
    assert c.moves_gradually and c.max_goal_speed == DEFAULTS.max_goal_speed == 0.25
    assert c.max_stiffness_rate == DEFAULTS.max_stiffness_rate == 1.0
    q, qd, dt = arm.q_home, np.zeros(7), 1e-3
    p0 = c.goal_position.copy()
    c.set_goal(p0 + [0.0, 0.0, 0.05])
    c.set_stiffness_scale(1.5)
    assert np.array_equal(c.goal_position, p0) and c.stiffness_scale == 1.0
    with pytest.warns(PendingTargetWarning, match="update"):
        c.torque(q, qd)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PendingTargetWarning)
        c.torque(q, qd)  # once per controller
    for k in range(1, 401):
        c.update(q, qd, dt)
        assert np.linalg.norm(c.goal_position - p0) <= min(0.25 * k * dt, 0.05) * (1 + 1e-9)
        assert c.stiffness_scale <= min(1.0 + k * dt, 1.5) + 1e-12
    assert np.linalg.norm(c.goal_position - p0) == pytest.approx(0.05, abs=1e-12)  # 0.2 s at 0.25 m/s
    assert c.stiffness_scale == pytest.approx(1.4, abs=1e-9)  # 0.4 s at 1 / s
    for _ in range(200):
        c.update(q, qd, dt)
    assert c.stiffness_scale == 1.5 and not c.state.has_pending_target


def test_default_rotational_damping_is_positive(arm):
    c = CartesianESController(arm, policy())
    assert np.linalg.eigvalsh(c.rot_damping).min() > 0


@pytest.mark.parametrize(
    "q, qd, match",
    [
        (np.zeros(6), np.zeros(7), r"q: expected shape \(7,\)"),
        (np.zeros(7), np.zeros(8), r"qdot: expected shape \(7,\)"),
        (np.r_[np.nan, np.zeros(6)], np.zeros(7), "q: expected finite values, got nan at index 0"),
        (np.zeros(7), np.r_[np.zeros(6), np.inf], "qdot: expected finite values"),
    ],
)
def test_bad_states(arm, q, qd, match):
    c = CartesianESController(arm, policy())
    with pytest.raises(ValueError, match=match):
        c.torque(q, qd)
    with pytest.raises(ValueError, match=match):
        c.terms(q, qd)


def test_bad_goals(arm):
    c = CartesianESController(arm, policy())
    with pytest.raises(ValueError, match="beyond the arm's reach"):
        c.set_goal([2.0, 0.0, 0.5])
    with pytest.raises(ValueError, match="position: expected a finite goal position"):
        c.set_goal([0.3, np.nan, 0.2])
    with pytest.raises(ValueError, match="rotation: expected a rotation matrix"):
        c.set_goal(c.goal_position, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="position"):
        c.set_goal([0.3, 0.2])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rot_stiffness": 0.0}, "rot_stiffness"),
        ({"rot_damping": -1.0}, "rot_damping"),
        ({"rot_damping": np.ones((3, 3))}, "rot_damping"),
        ({"joint_damping": 0.0}, "joint_damping"),
        ({"joint_damping": [0.1] * 6}, "joint_damping"),
        ({"torque_limits": "max"}, "torque_limits"),
        ({"torque_limits": ([1.0] * 7, [2.0] * 7)}, "torque_limits"),
        ({"posture": PostureTerm(-1.0)}, "posture.stiffness"),
        ({"joint_limits": JointLimitTerm(margin=5.0)}, "joint_limits.margin"),
    ],
)
def test_bad_settings(arm, kwargs, match):
    with pytest.raises(ValueError, match=match):
        CartesianESController(arm, policy(), **kwargs)


def test_policy_must_be_three_dimensional(arm):
    with pytest.raises(ValueError, match="policy: expected a translational policy with dim 3"):
        CartesianESController(arm, es.ESPolicy(2, (4,), (3,)))


def test_overflowing_policy_raises_instead_of_nan_torque(arm):
    pi = es.ESPolicy(3, (4,), (3,))
    c = CartesianESController(arm, pi)
    pi.set_params(np.full(pi.num_params, 1e300))
    q, qd = random_states(arm, 1)
    with pytest.raises(es.NonFiniteOutputError):
        c.torque(q[0], qd[0])
    with pytest.raises(es.NonFiniteOutputError):
        c.torque_reference(q[0], qd[0])


def test_batched_kinematics_is_named_and_matches_the_robot(arm):
    """ctrl.kinematics: one batched function, fields by name, equal to the robot's own
    forward kinematics / Jacobian / gravity row by row, any leading batch shape."""
    c = CartesianESController(arm, policy())
    q, qd = random_states(arm, 6, seed=7)
    kin = c.kinematics(q.reshape(2, 3, 7), qd.reshape(2, 3, 7))
    assert kin.J.shape == (2, 3, 6, 7) and kin.R.shape == (2, 3, 3, 3) and kin.w.shape == (2, 3, 3)
    for i in range(6):
        a, b = divmod(i, 3)
        p, R = arm.forward_kinematics(q[i])
        J = arm.jacobian(q[i])
        assert np.allclose(kin.p[a, b], p) and np.allclose(kin.R[a, b], R) and np.allclose(kin.J[a, b], J)
        assert np.allclose(kin.g[a, b], arm.gravity(q[i]))
        assert np.allclose(kin.xdot[a, b], J[:3] @ qd[i]) and np.allclose(kin.w[a, b], J[3:] @ qd[i])
        one = c.kinematics(q[i], qd[i])
        assert all(np.allclose(getattr(one, f), getattr(kin, f)[a, b]) for f in one._fields)
    with pytest.raises(es.InvalidInputError, match="q, qdot"):
        c.kinematics(q, qd[:, :6])
    with pytest.raises(es.InvalidInputError, match="qdot"):
        c.kinematics(q[0], np.full(7, np.nan))


def test_law_torque_batched_equals_rows_and_the_controller(arm):
    """law_torque over a batch equals the controller's torque row by row (one law)."""
    from es_impedance.control.controller import law_torque

    pi = policy()
    c = CartesianESController(arm, pi)
    q, qd = random_states(arm, 5, seed=8)
    kin = c.kinematics(q, qd)
    u = pi.action(kin.p - c.goal_position, kin.xdot)
    tau, m_rot = law_torque(kin, qd, u, c.goal_rotation, c.rot_stiffness, c.rot_damping, c.joint_damping)
    for i in range(5):
        assert np.allclose(tau[i], c.torque(q[i], qd[i]), rtol=1e-12, atol=1e-12)
        t = c.terms(q[i], qd[i])
        assert np.allclose(m_rot[i], t.m_rot, rtol=1e-12, atol=1e-12)
        expected = -c.rot_stiffness * rotation_error(kin.R[i], c.goal_rotation) - c.rot_damping @ kin.w[i]
        assert np.allclose(m_rot[i], expected, rtol=1e-12, atol=1e-12)
    bad = kin._replace(g=np.full_like(kin.g, np.inf))
    with pytest.raises(es.NonFiniteOutputError):
        law_torque(bad, qd, u, c.goal_rotation, c.rot_stiffness, c.rot_damping, c.joint_damping)


def test_rotation_error_matches_its_definition_batched(arm):
    """The compiled vee equals vee((R_e - R_e^T)/2) written out in numpy, for (..., 3, 3)."""
    rng = np.random.default_rng(4)
    R = np.stack([pin.exp3(rng.normal(size=3)) for _ in range(6)]).reshape(2, 3, 3, 3)
    G = pin.exp3(rng.normal(size=3))
    Re = R @ G.T
    S = 0.5 * (Re - np.swapaxes(Re, -1, -2))
    expected = np.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], axis=-1)
    assert np.allclose(rotation_error(R, G), expected, rtol=0, atol=1e-15)
    assert rotation_error(R[0, 0], G).shape == (3,)
