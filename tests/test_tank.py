"""EnergyTank and the controller's moving goal / stiffness scale / feed-forward
(es_impedance.control.tank): the update step equals the pure law for a constant goal, the exact
sample-instant energy balance, speed limits, an empty tank stops the goal, bad input."""

import json
import math

import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController, JointLimitTerm, PostureTerm
from es_impedance.control.spec import NO_RATE_LIMITS
from es_impedance.robots import load_robot

DT = 1e-3


@pytest.fixture(scope="module")
def arm():
    return load_robot("yumi_right")


def policy(seed=0, scale=0.3):
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed, eta_init=80.0, eta_bounds=(1e-3, 1e4), d_min=5.0)
    pi.set_params(pi.get_params() + scale * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def states(arm, n, seed=0, speed=0.5):
    rng = np.random.default_rng(seed)
    q = np.clip(arm.q_home + rng.normal(scale=0.3, size=(n, arm.nq)), arm.lower, arm.upper)
    return q, rng.normal(scale=speed, size=(n, arm.nq))


def H(c, q, qd):
    return c.total_energy(q, qd)


# ---------------------------------------------------------------------- the tank itself
def test_tank_bounds_and_counters():
    t = es.EnergyTank(2.0, 0.5, fill_fraction=0.25)
    assert t.energy == 0.5 and t.level == 0.25
    assert t.withdraw(0.4) and t.energy == pytest.approx(0.1)
    assert not t.withdraw(0.2) and t.energy == pytest.approx(0.1) and t.refused == 1  # refused, nothing paid
    assert t.credit_dissipation(20.0, 1.0) == pytest.approx(0.1 + 5.0 - 2.0)  # spill above capacity
    assert t.energy == 2.0
    assert t.withdraw(-1.0) and t.energy == 2.0 and t.returned == 1.0  # returned energy also spills
    s = t.state()
    assert es.TankState.from_dict(json.loads(json.dumps(s.to_dict()))) == s


@pytest.mark.parametrize("kw, name", [
    ({"capacity": 0.0}, "capacity"), ({"capacity": math.inf}, "capacity"), ({"capacity": float("nan")}, "capacity"),
    ({"capacity": 1.0, "initial": 2.0}, "initial"), ({"capacity": 1.0, "initial": -0.1}, "initial"),
    ({"capacity": 1.0, "fill_fraction": 0.0}, "fill_fraction"), ({"capacity": 1.0, "fill_fraction": 1.5}, "fill_fraction"),
])
def test_tank_rejects_bad_settings(kw, name):
    with pytest.raises(es.InvalidInputError, match=name):
        es.EnergyTank(**kw)


# ---------------------------------------------------------------------- update == torque
@pytest.mark.parametrize("extras", [False, True])
def test_update_with_tank_and_constant_goal_equals_torque(arm, extras):
    kw = {"posture": PostureTerm(2.0), "joint_limits": JointLimitTerm(0.2, 5.0), "torque_limits": "robot"} if extras else {}
    pi = policy()
    c = CartesianESController(arm, pi, tank=es.EnergyTank(1.0), feedforward=True, **kw)
    ref = CartesianESController(arm, pi, **NO_RATE_LIMITS, **kw)
    for q, qd in zip(*states(arm, 30)):
        assert np.array_equal(c.update(q, qd, DT), ref.torque(q, qd))
        assert np.array_equal(c.torque(q, qd), ref.torque(q, qd))
    assert c.tank.energy > 0.5  # credited from the dissipation
    # after a goal motion has settled the goal is constant again: no stale feed-forward
    c.set_goal(c.goal_position + [0.0, 0.0011, 0.0])  # the last step is a partial one
    q, qd = states(arm, 1, seed=11)
    for _ in range(20):
        c.update(q[0], qd[0], DT)
    assert c._goal_settled
    ref.set_goal(c.goal_position)
    for q, qd in zip(*states(arm, 5, seed=12)):
        assert np.array_equal(c.update(q, qd, DT), ref.torque(q, qd))


def test_compiled_step_matches_numpy_twin_with_scale_and_feedforward(arm):
    """The compiled step (stiffness scale, feed-forward, energy bookkeeping) equals its
    numpy twin (the policy's action, potential gradient and damping)."""
    c = CartesianESController(arm, policy(), posture=PostureTerm(1.0))
    c.stiffness_scale = 1.7
    rng = np.random.default_rng(2)
    for q, qd in zip(*states(arm, 20, seed=2)):
        v_ref = rng.normal(scale=0.3, size=6)
        tau = c._torque(q, qd, v_ref)
        aux = c._aux.copy()
        tau_ref = c._step_reference(q, qd, v_ref)
        assert np.allclose(tau, tau_ref, rtol=1e-10, atol=1e-10)
        assert np.allclose(aux, c._aux, rtol=1e-9, atol=1e-12)
    # the bookkeeping means what it says: potential, dissipation, feed-forward power
    q, qd = states(arm, 1, seed=9)
    q, qd = q[0], qd[0]
    c._torque(q, qd, np.zeros(6))
    p, R = arm.forward_kinematics(q)
    assert c._aux[0] == pytest.approx(float(c.policy.potential(p - c.goal_position)), rel=1e-10)
    assert c._aux[1] == pytest.approx(c.dissipation(q, qd), rel=1e-10)
    assert c._aux[2] == 0.0
    assert c._aux[3] * c.rot_stiffness * c.stiffness_scale == pytest.approx(c.rotational_potential(R), rel=1e-10)


def test_stiffness_scale_scales_potential_and_spring_forces(arm):
    c = CartesianESController(arm, policy(), **NO_RATE_LIMITS)
    q = np.clip(arm.q_home + 0.2, arm.lower, arm.upper)
    V1, t1 = c.potential_energy(q), c.terms(q, np.zeros(7))
    c.set_stiffness_scale(2.5)  # no tank, no rate limits: applies at once
    V2, t2 = c.potential_energy(q), c.terms(q, np.zeros(7))
    assert V2 == pytest.approx(2.5 * V1, rel=1e-12)
    assert np.allclose(t2.u, 2.5 * t1.u) and np.allclose(t2.m_rot, 2.5 * t1.m_rot)
    assert np.allclose(c.torque(q, np.zeros(7)), t2.tau, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- moving goal
def test_without_tank_or_limits_set_goal_jumps(arm):
    c = CartesianESController(arm, policy(), **NO_RATE_LIMITS)
    target = c.goal_position + [0.0, 0.1, -0.05]
    c.set_goal(target)
    assert np.array_equal(c.goal_position, target)


def test_goal_speed_limits_respected_and_target_reached(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(50.0, 50.0), max_goal_speed=0.1,
                              max_goal_angular_speed=0.5)
    q, qd = arm.q_home, np.zeros(7)
    p0, R0 = c.goal_position.copy(), c.goal_rotation.copy()
    target_R = pin.exp3(np.array([0.0, 0.0, 0.3])) @ R0
    c.set_goal(p0 + [0.0, 0.05, 0.0], target_R)
    assert np.array_equal(c.goal_position, p0)  # a target, not a jump
    prev_p, prev_R = p0, R0
    for k in range(1000):
        c.update(q, qd, DT)
        step = np.linalg.norm(c.goal_position - prev_p)
        ang = np.linalg.norm(pin.log3(c.goal_rotation @ prev_R.T))
        assert step <= 0.1 * DT * (1 + 1e-9) and ang <= 0.5 * DT * (1 + 1e-9)
        prev_p, prev_R = c.goal_position.copy(), c.goal_rotation.copy()
    assert np.array_equal(c.goal_position, c.target_position) and np.allclose(c.goal_rotation, target_R)


def test_goal_and_stiffness_steps_conserve_H_exactly_at_the_sample(arm):
    """At a fixed state at rest (no dissipation credit), every goal and stiffness step is
    paid by its exact potential change: H = V + T does not change (but for what spills at
    capacity), the tank never goes negative, and when the tank is empty the goal stops."""
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(0.05, 0.05), max_goal_speed=0.5,
                              max_goal_angular_speed=2.0)
    q = np.clip(arm.q_home + 0.1, arm.lower, arm.upper)
    qd = np.zeros(7)
    H0 = H(c, q, qd)
    c.set_goal(c.goal_position + [0.0, 0.0, 0.3])
    moved = []
    for k in range(400):
        before = c.goal_position.copy()
        c.update(q, qd, DT)
        moved.append(np.linalg.norm(c.goal_position - before))
        assert c.tank.energy >= 0.0
        assert H(c, q, qd) + c.tank.spilled == pytest.approx(H0, abs=1e-9)
    assert c.tank.energy == pytest.approx(0.0, abs=1e-9)  # spent ...
    assert moved[-1] == 0.0 and not np.allclose(c.goal_position, c.target_position)  # ... and the goal waits
    assert c.last_update.goal_fraction == 0.0
    # a stiffness increase the tank cannot pay waits too; a decrease refills the tank
    k0 = c.stiffness_scale
    c.set_stiffness_scale(3.0)
    c.update(q, qd, DT)
    assert c.stiffness_scale == pytest.approx(k0, abs=1e-6)
    assert H(c, q, qd) + c.tank.spilled == pytest.approx(H0, abs=1e-9)
    c.set_stiffness_scale(0.5)
    c.update(q, qd, DT)
    assert c.tank.energy > 0.0 and H(c, q, qd) + c.tank.spilled == pytest.approx(H0, abs=1e-9)


def test_moving_goal_without_tank_raises_H(arm):
    """The broken counterpart of the test above: the same goal motion without a tank
    (speed-limited, unpaid) raises H at the samples: the check can fail."""
    c = CartesianESController(arm, policy(), max_goal_speed=0.5)
    q = arm.q_home  # the tool at the goal: moving the goal away raises V
    H0 = H(c, q, np.zeros(7))
    c.set_goal(c.goal_position + [0.0, 0.0, 0.3])
    for _ in range(100):
        c.update(q, np.zeros(7), DT)
    assert H(c, q, np.zeros(7)) > H0 + 0.05


def test_partial_stiffness_increase_spends_exactly_the_tank(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(1.0, 0.01), max_stiffness_rate=math.inf)
    q = np.clip(arm.q_home + 0.15, arm.lower, arm.upper)
    H0 = H(c, q, np.zeros(7))
    c.set_stiffness_scale(10.0)
    c.update(q, np.zeros(7), DT)
    assert 1.0 < c.stiffness_scale < 10.0
    assert c.tank.energy == pytest.approx(0.0, abs=1e-12) and H(c, q, np.zeros(7)) == pytest.approx(H0, abs=1e-12)


def test_feedforward_is_paid_and_dropped_when_the_tank_is_empty(arm):
    """The goal moves towards the tool (-y, which returns energy) while the tool moves +y:
    the feed-forward damper on xdot - xdot* pushes along -y against the motion, i.e. it
    would inject energy. A tank that holds enough pays it; a (tiny) tank that cannot runs
    the step without feed-forward."""
    q = arm.q_home
    p_home, R_home = arm.forward_kinematics(q)
    qd = np.linalg.pinv(arm.jacobian(q)[:3]) @ np.array([0.0, 0.5, 0.0])
    for capacity, paid in ((1.0, True), (1e-9, False)):
        c = CartesianESController(arm, policy(), tank=es.EnergyTank(capacity, capacity), feedforward=True,
                                  goal=(p_home + [0.0, 0.02, 0.0], R_home), max_goal_speed=0.01)
        c.set_goal(p_home)
        tau = c.update(q, qd, DT)
        info = c.last_update
        assert info.goal_fraction == 1.0 and info.goal_cost < 0.0
        assert info.feedforward is paid and (info.feedforward_cost > 0.0) is paid
        assert c.tank.energy >= 0.0
        if not paid:  # the torque is the plain law at the new goal
            plain = CartesianESController(arm, c.policy, goal=(c.goal_position, c.goal_rotation))
            assert np.allclose(tau, plain.torque(q, qd), rtol=1e-12, atol=1e-12)
    assert es.UpdateInfo.from_dict(json.loads(json.dumps(info.to_dict()))) == info


def test_tank_credit_is_a_fraction_of_past_dissipation(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(10.0, 0.0, fill_fraction=0.5))
    q, qd = states(arm, 2, seed=4)
    if c.dissipation(q[1], qd[1]) < c.dissipation(q[0], qd[0]):  # the smaller power comes first
        q, qd = q[::-1], qd[::-1]
    c.update(q[0], qd[0], DT)
    assert c.tank.energy == 0.0  # no completed period yet
    c.update(q[1], qd[1], DT)
    P = min(c.dissipation(q[0], qd[0]), c.dissipation(q[1], qd[1]))
    assert c.tank.energy == pytest.approx(0.5 * P * DT, rel=1e-9)


def test_numpy_policy_path_matches(arm):
    """A policy the kernel does not serve takes the numpy twin through update as well."""
    pi = policy()
    c_fast = CartesianESController(arm, pi, tank=es.EnergyTank(1.0), feedforward=True, max_goal_speed=0.2)

    class Slow(es.ESPolicy):  # same law, not the built-in type: the reference path
        pass

    slow = Slow(3, (24, 24), (12, 12), seed=0, eta_init=80.0, eta_bounds=(1e-3, 1e4), d_min=5.0)
    slow.set_params(pi.get_params())
    c_slow = CartesianESController(arm, slow, tank=es.EnergyTank(1.0), feedforward=True, max_goal_speed=0.2)
    assert not c_slow._uses_kernel()
    for c in (c_fast, c_slow):
        c.set_goal(c.goal_position + [0.0, 0.03, 0.0])
    for q, qd in zip(*states(arm, 10, seed=6)):
        assert np.allclose(c_fast.update(q, qd, DT), c_slow.update(q, qd, DT), rtol=1e-9, atol=1e-9)
    assert c_fast.tank.energy == pytest.approx(c_slow.tank.energy, rel=1e-9)


@pytest.mark.parametrize("call, name", [
    (lambda c, q: c.update(q, np.zeros(7), 0.0), "dt"),
    (lambda c, q: c.update(q, np.zeros(7), float("nan")), "dt"),
    (lambda c, q: c.update(q, np.zeros(7), math.inf), "dt"),
    (lambda c, q: c.update(q, np.full(7, np.nan), 1e-3), "qdot"),
    (lambda c, q: c.set_stiffness_scale(0.0), "k"),
    (lambda c, q: c.set_stiffness_scale(math.inf), "k"),
    (lambda c, q: c.set_goal([0.0, 0.0, np.nan]), "position"),
    (lambda c, q: c.set_goal([5.0, 0.0, 0.0]), "position"),
])
def test_bad_input_is_named(arm, call, name):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(1.0))
    with pytest.raises(es.InvalidInputError, match=name):
        call(c, arm.q_home)


@pytest.mark.parametrize("kw, name", [
    ({"tank": 1.0}, "tank"), ({"max_goal_speed": 0.0}, "max_goal_speed"),
    ({"max_goal_angular_speed": -1.0}, "max_goal_angular_speed"), ({"feedforward": 1}, "feedforward"),
])
def test_bad_settings_are_named(arm, kw, name):
    with pytest.raises(es.InvalidInputError, match=name):
        CartesianESController(arm, policy(), **kw)


def test_scaled_controller_keeps_the_pointwise_power_balance(arm):
    """With a stiffness scale != 1 the law is still passive with respect to the scaled
    storage: verify's power balance (analytic and finite differences) is exact."""
    from verify.controller import power_balance

    c = CartesianESController(arm, policy(), **NO_RATE_LIMITS)
    c.set_stiffness_scale(1.8)
    rng = np.random.default_rng(3)
    for q, qd in zip(*states(arm, 5, seed=3)):
        b = power_balance(c, q, qd, rng.standard_normal(7))
        assert abs(b["dVdt"] - b["predicted"]) <= 1e-9 * b["scale"]
        assert abs(b["potential"] - b["potential_fd"]) <= 1e-6 * b["scale"] + b["fd_noise"]


def test_tank_from_a_controller_spec(arm):
    """The tank settings travel in a ControllerSpec's JSON options (what `es-impedance yumi
    --trajectory` certifies and runs)."""
    spec = es.ControllerSpec(robot="yumi_right", options={"tank": {"capacity": 2.0, "initial": 0.5},
                                                         "max_goal_speed": 0.1, "feedforward": True})
    c = es.ControllerSpec.from_json(spec.to_json()).build(policy(), robot=arm)
    assert isinstance(c.tank, es.EnergyTank) and c.tank.energy == 0.5 and c.max_goal_speed == 0.1 and c.feedforward
    with pytest.raises(es.InvalidInputError, match="tank"):
        CartesianESController(arm, policy(), tank={"volume": 1.0})
