"""Admittance mode's virtual model (no network): passivity with respect to the measured
wrench, the reference limits (which keep it and which are only logged), the tracking
clamp, braking; the torque variant on the same code path; settings validation."""

import numpy as np
import pytest

import broken_policies
import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.egm.admittance import VirtualArm, VirtualModelConfig
from es_impedance.egm.control import ImpedanceLoop
from es_impedance.egm.safety import SafetyConfig
from es_impedance.egm.simulated_arm import MuJoCoEGMTransport, MuJoCoTorqueTransport, SimulatedArm
from es_impedance.exceptions import InvalidInputError

OFFSET = np.array([0.03, 0.04, -0.05])


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


def stiff_policy():
    return es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0)


def controller(arm, policy=None, offset=OFFSET):
    p0, R0 = arm.forward_kinematics(arm.q_home)
    return CartesianESController(arm, stiff_policy() if policy is None else policy, goal=(p0 + offset, R0))


def virtual(arm, policy=None, safety=None, **cfg):
    safety = SafetyConfig(max_speed=arm.velocity_limit, max_acceleration=1e6) if safety is None else safety
    va = VirtualArm(controller(arm, policy), safety.resolved(arm), VirtualModelConfig(**cfg))
    va.reset(arm.q_home)
    return va


def wrench_sequence(seed=0, n=60, scale=(8, 8, 8, 0.5, 0.5, 0.5)):
    W = np.random.default_rng(seed).normal(size=(n, 6)) * np.asarray(scale)
    return lambda k: W[(k // 25) % n]


def ledger(va, wrench, steps):
    """max over time of V(t) - V(0) - (work of the wrench): <= 0 for a passive model."""
    V0 = va.storage()
    worst = -np.inf
    flags = set()
    for k in range(steps):
        f = va.step(wrench(k))
        flags |= {name for name in ("speed", "acceleration", "joint") if getattr(f, name)}
        worst = max(worst, va.storage() - V0 - va.energy_in)
    return worst, flags


TOL = 1e-6  # J; the semi-implicit integrator is slightly dissipative at 2 ms


@pytest.mark.parametrize("damping, added_inertia", [(None, 0.0), (0.0, 0.0), (None, 0.5)])
def test_virtual_model_is_passive_wrt_measured_wrench(arm, damping, added_inertia):
    va = virtual(arm, damping=damping, added_inertia=added_inertia)
    worst, _ = ledger(va, wrench_sequence(), 1500)
    assert abs(va.energy_in) > 1.0  # the wrench did real work on the model
    assert worst <= TOL


def test_energy_injecting_policy_breaks_the_ledger(arm):
    """The same ledger fails for a policy whose force is not a potential gradient."""
    curl = broken_policies.non_gradient_action(3)
    curl.omega = 20.0
    va = virtual(arm, policy=curl)
    worst, _ = ledger(va, lambda k: None, 1500)
    assert worst > 0.1


def test_speed_limit_keeps_passivity_and_bounds_the_reference(arm):
    vmax = 0.2
    va = virtual(arm, safety=SafetyConfig(max_speed=vmax, max_acceleration=1e6))
    wrench = wrench_sequence(scale=(40, 40, 40, 2, 2, 2))
    V0 = va.storage()
    seen = False
    for k in range(600):
        f = va.step(wrench(k))
        seen |= f.speed
        assert np.abs(va.v).max() <= vmax * (1 + 1e-12)
        assert va.storage() - V0 - va.energy_in <= TOL
    assert seen


def test_joint_limit_stop_is_inelastic_and_holds_the_soft_limit(arm):
    va = virtual(arm)
    s = va.safety
    q0 = arm.q_home.copy()
    q0[4] = s.upper[4] - 0.01
    v0 = np.zeros(7)
    v0[4] = 2.0
    va.reset(q0, v0)
    V0 = va.storage()
    hits = 0
    for _ in range(200):
        f = va.step(None)
        hits += f.joint
        assert va.q[4] <= s.upper[4] + 1e-12
        assert va.storage() <= V0 + TOL
    assert hits >= 1


def test_acceleration_limit_bounds_the_reference_and_is_flagged(arm):
    amax = 2.0
    va = virtual(arm, safety=SafetyConfig(max_acceleration=amax), damping=0.0)
    T = va.safety.period
    flagged = False
    for _ in range(100):
        v = va.v.copy()
        f = va.step(None)
        flagged |= f.acceleration
        assert np.abs(va.v - v).max() <= amax * T * (1 + 1e-9) + 1e-12
    assert flagged


def _pair(arm, safety, **cfg):
    ctrl = controller(arm)
    res = safety.resolved(arm)
    return (VirtualArm(ctrl, res, VirtualModelConfig(**cfg)),
            VirtualArm(ctrl, res, VirtualModelConfig(**cfg), compiled=False))


@pytest.mark.parametrize("case", ["free", "speed", "acceleration", "joint"])
def test_compiled_step_matches_the_numpy_reference(arm, case):
    """One period of the compiled virtual arm (numba integrator, compiled torque) equals
    the numpy reference from the same state, limits included, along a reference run."""
    safety = {
        "free": SafetyConfig(max_speed=arm.velocity_limit, max_acceleration=1e6),
        "speed": SafetyConfig(max_speed=0.2, max_acceleration=1e6),
        "acceleration": SafetyConfig(max_acceleration=2.0),
        "joint": SafetyConfig(max_speed=arm.velocity_limit, max_acceleration=1e6),
    }[case]
    fast, ref = _pair(arm, safety, damping=0.0 if case == "acceleration" else None)
    q0, v0 = arm.q_home.copy(), np.zeros(7)
    if case == "joint":
        q0[4], v0[4] = ref.safety.upper[4] - 0.01, 2.0
    ref.reset(q0, v0)
    wrench = wrench_sequence(scale=(40, 40, 40, 2, 2, 2)) if case != "joint" else (lambda k: None)
    seen = set()
    for k in range(300):
        fast.reset(ref.q, ref.v)
        w = wrench(k)
        e_before = ref.energy_in
        f_fast, f_ref = fast.step(w), ref.step(w)
        np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.v, ref.v, rtol=1e-10, atol=1e-10)
        assert f_fast == f_ref
        assert fast.energy_in == pytest.approx(ref.energy_in - e_before, rel=1e-9, abs=1e-12)
        seen |= {n for n in ("speed", "acceleration", "joint") if getattr(f_ref, n)}
    if case != "free":
        assert case in seen  # the case exercised its limit


def test_compiled_step_rejects_a_non_finite_state(arm):
    fast, _ = _pair(arm, SafetyConfig())
    fast.q = arm.q_home.copy()
    fast.v = np.full(7, np.nan)
    with pytest.raises(es.exceptions.NonFiniteOutputError):
        fast.step(None)


def test_tracking_clamp_keeps_reference_near_a_stuck_robot(arm):
    va = virtual(arm, safety=SafetyConfig(tracking_limit=0.05), damping=0.0)
    stuck = arm.q_home.copy()
    clamped = 0
    for _ in range(300):
        va.step(None)
        clamped += va.clamp_to(stuck)
        assert np.abs(va.q - stuck).max() <= 0.05 + 1e-12
    assert clamped > 0
    free = virtual(arm, damping=0.0)
    for _ in range(300):
        free.step(None)
    assert np.abs(free.q - stuck).max() > 0.05  # without the clamp the reference leaves


def test_brake_decelerates_at_the_limit_to_rest(arm):
    va = virtual(arm, safety=SafetyConfig(max_acceleration=5.0))
    v0 = np.array([0.3, -0.2, 0.1, 0.2, 0.0, -0.1, 0.1])
    va.reset(arm.q_home, v0)
    T = va.safety.period
    for _ in range(40):
        v = va.v.copy()
        va.brake()
        assert np.abs(va.v - v).max() <= 5.0 * T * (1 + 1e-9)
        assert np.all(np.abs(va.v) <= np.abs(v) + 1e-15)
    assert np.all(va.v == 0)


# ------------------------------------------------------------------ both modes, one loop
@pytest.mark.parametrize("mode", ["admittance", "torque"])
def test_both_modes_reach_the_goal_in_simulation(arm, mode):
    c = controller(arm)
    sim = SimulatedArm(arm)
    transport = MuJoCoEGMTransport(sim) if mode == "admittance" else MuJoCoTorqueTransport(sim)
    loop = ImpedanceLoop(c, transport, mode=mode)
    loop.start(q_expected=arm.q_home)
    res = loop.run(duration=3.0, handle_sigint=False)
    assert res.reason == "duration" and res.clean
    p, _ = sim.tool_pose()
    assert np.linalg.norm(p - c.goal_position) < 2e-3
    fb = loop.last_feedback
    if mode == "torque":  # a clean stop ends on the hold torque g(q) - D qd
        assert np.allclose(loop.last_command[0], loop.robot.gravity(fb.q) - loop.hold_damping * fb.qdot)
    else:
        q_ref, qd_ref = loop.last_command
        assert np.abs(qd_ref).max() < 1e-9  # clean stop: braked to rest


def test_torque_mode_step_sends_the_controller_torque(arm):
    c = controller(arm)
    sim = SimulatedArm(arm)
    loop = ImpedanceLoop(c, MuJoCoTorqueTransport(sim), mode="torque")
    loop.start()
    for _ in range(50):
        assert loop.step() is None
    fb = loop.last_feedback
    assert np.array_equal(loop.last_command[0], c.torque(fb.q, fb.qdot))


def test_torque_mode_without_speeds_stops_with_controller_error(arm):
    sim = SimulatedArm(arm)
    loop = ImpedanceLoop(controller(arm), MuJoCoEGMTransport(sim), mode="torque")
    loop.start()
    res = loop.run(duration=1.0, handle_sigint=False)
    assert res.reason == "controller_error" and not res.clean
    assert "controller_error" in loop.log.kinds()


def test_settings_are_validated(arm):
    c = controller(arm)
    sim = SimulatedArm(arm)
    with pytest.raises(InvalidInputError, match="stop_after"):
        ImpedanceLoop(c, MuJoCoEGMTransport(sim), safety=SafetyConfig(hold_after=0.5, stop_after=0.2))
    with pytest.raises(InvalidInputError, match="max_speed"):
        ImpedanceLoop(c, MuJoCoEGMTransport(sim), safety=SafetyConfig(max_speed=100.0))
    with pytest.raises(InvalidInputError, match="damping"):
        ImpedanceLoop(c, MuJoCoEGMTransport(sim), virtual=VirtualModelConfig(damping=-1.0))
    with pytest.raises(InvalidInputError, match="substeps"):
        ImpedanceLoop(c, MuJoCoEGMTransport(sim), virtual=VirtualModelConfig(substeps=0))
    with pytest.raises(InvalidInputError, match="mode"):
        ImpedanceLoop(c, MuJoCoEGMTransport(sim), mode="velocity")
    loop = ImpedanceLoop(c, MuJoCoEGMTransport(sim))
    with pytest.raises(InvalidInputError, match="start"):
        loop.run(duration=0.1)


def test_full_garbage_collection_runs_before_streaming_not_inside_run(arm, monkeypatch):
    """gc.collect() can take ~0.5 s in a large process: start() (before the feedback
    checks) does it; run() must not, or the first cycles miss their deadlines."""
    import gc

    calls = []
    real_collect = gc.collect
    monkeypatch.setattr(gc, "collect", lambda *a: calls.append("collect") or real_collect(*a))
    sim = SimulatedArm(arm)
    loop = ImpedanceLoop(controller(arm), MuJoCoTorqueTransport(sim), mode="torque")
    loop.start()
    assert calls == ["collect"]
    res = loop.run(max_cycles=20, handle_sigint=False)
    assert res.cycles >= 20 and calls == ["collect"]
