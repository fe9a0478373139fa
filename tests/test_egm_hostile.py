"""Hostile or broken input to the EGM layer, without a network: the sequence filter, the
plausibility gate, the reference rate limiter, the watchdog, the pinned safety defaults,
and the loop fed corrupted feedback by a lock-step MuJoCo transport (NaN joints, a joint
jumping 0.5 rad, joints lacking motor / RAPID / EGM state, a torque-mode joint-limit stop).

Each test names the guarantee it pins; each fails on the mutation noted in its docstring.
Why one module of this length: every test drives the same hostile-feedback loop fixtures.
"""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("abb_robot_client")

import es_impedance as es  # noqa: E402
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.egm.control import ImpedanceLoop  # noqa: E402
from es_impedance.egm.errors import StartRefused  # noqa: E402
from es_impedance.egm.plausibility import FeedbackGate, ReferenceLimiter  # noqa: E402
from es_impedance.egm.safety import SafetyConfig, Watchdog  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.simulated_arm import MuJoCoEGMTransport, MuJoCoTorqueTransport, SimulatedArm  # noqa: E402
from es_impedance.egm.wire import Feedback, SequenceFilter  # noqa: E402
from es_impedance.exceptions import InvalidInputError, NonFiniteOutputError  # noqa: E402

U32 = 1 << 32


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


@pytest.fixture(scope="module")
def policy():
    return es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0)


def controller(arm, policy, offset=(0.03, 0.04, -0.05)):
    p0, R0 = arm.forward_kinematics(arm.q_home)
    return CartesianESController(arm, policy, goal=(p0 + np.asarray(offset), R0))


class Tamper:
    """A lock-step transport whose feedback ``edit(cycle, fb) -> fb`` may corrupt."""

    def __init__(self, inner, edit):
        self.inner, self.edit, self.n = inner, edit, 0
        self.clock = inner.clock
        self.last_ready, self.last_drained = 0.0, 1
        self._sent = True

    def receive(self, timeout=0.0):
        if not self._sent and isinstance(self.inner, MuJoCoEGMTransport):
            self.inner.sim.egm_cycle()  # the robot keeps its clock when the loop sends nothing
        self._sent = False
        fb = self.inner.receive(timeout)
        self.n += 1
        return None if fb is None else self.edit(self.n, fb)

    def send_reference(self, q, qd):
        self._sent = True
        return self.inner.send_reference(q, qd)

    def send_torque(self, tau):
        self._sent = True
        return self.inner.send_torque(tau)

    def close(self):
        self.inner.close()


# ------------------------------------------------------------------ sequence numbers
def test_one_packet_with_a_huge_sequence_jump_neither_takes_over_nor_kills_the_stream():
    """Seqno + 2**31 - 1 was accepted and every genuine packet after it rejected.
    Fails when the jump limit is removed (SequenceFilter(max_jump=None) behaviour)."""
    f = SequenceFilter()
    for s in range(100, 110):
        assert f.accept(s)
    assert not f.accept(109 + (1 << 31) - 1)  # the forgery
    assert all(f.accept(s) for s in range(110, 130))  # the genuine robot goes on
    assert f.last == 129 and f.resyncs == 0


def test_the_sequence_resynchronises_only_after_consecutive_agreeing_packets():
    f = SequenceFilter(max_jump=25, resync_after=3)
    assert f.accept(10)
    assert not f.accept(5000) and not f.accept(5001)  # two agreeing: not yet
    assert f.accept(11)  # a genuine packet in between breaks the candidate run
    assert not f.accept(5002) and not f.accept(5003)
    assert f.accept(5004)  # third consecutive agreeing packet: resync
    assert f.last == 5004 and f.resyncs == 1
    assert not f.accept(12)  # the old numbering is now old
    # a robot that restarted its count from 0 is followed after three packets
    g = SequenceFilter()
    g.accept(U32 - 2)
    assert g.accept(U32 - 1) and g.accept(3)  # wrap-around is a small step
    assert not g.accept(3) and not g.accept(2)  # duplicate, older
    assert [g.accept(s) for s in (900, 901, 902)] == [False, False, True]


def test_sequence_filter_settings_are_validated():
    for bad in (0, -1, 1 << 31, 2.5, True):
        with pytest.raises(InvalidInputError, match="max_jump"):
            SequenceFilter(max_jump=bad)
    with pytest.raises(InvalidInputError, match="resync_after"):
        SequenceFilter(resync_after=0)


# ------------------------------------------------------------------ plausibility gate
def _gate(arm, **safety):
    return FeedbackGate(SafetyConfig(**safety).resolved(arm), arm.velocity_limit)


def test_gate_rejects_joints_that_moved_faster_than_the_arm_can(arm):
    """Fails when the motion check is removed or written as `jump > allowed` (NaN passes)."""
    g = _gate(arm)
    q = arm.q_home.copy()
    g.commit(Feedback(q=q, received=0.0))
    ok = q.copy()
    ok[0] += 0.9 * arm.velocity_limit[0] * 0.004
    assert g.check(Feedback(q=ok, received=0.004)) is None
    bad = q.copy()
    bad[0] += 0.5  # one corrupted in-limit packet, joint 1 + 0.5 rad
    reason, message = g.check(Feedback(q=bad, received=0.004))
    assert reason == "implausible_motion" and "joint 0 moved 0.5000 rad" in message
    nan = q.copy()
    nan[3] = np.nan
    assert g.check(Feedback(q=nan, received=0.004))[0] == "implausible_motion"
    # the same 0.5 rad is plausible after long enough (the real arm may have been moved)
    assert g.check(Feedback(q=bad, received=0.2)) is None


def test_gate_rejects_feedback_that_stays_away_from_the_reference(arm):
    """A position-controlled arm follows its reference: disagreement beyond the tracking
    limit is tolerated for implausible_window s, then rejected until it agrees again."""
    g = _gate(arm, tracking_limit=0.05, implausible_window=0.02)
    q = arm.q_home.copy()
    g.reference = q.copy()
    g.commit(Feedback(q=q, received=0.0))
    far = q.copy()
    t = 0.0
    verdicts = []
    for _ in range(12):  # the measurement walks away at a plausible speed
        t += 0.004
        far = far + np.r_[0.01, np.zeros(6)]
        fb = Feedback(q=far.copy(), received=t)
        why = g.check(fb)
        verdicts.append(why is None)
        if why is None:
            g.commit(fb)
        else:
            g.reject()
    first_bad = verdicts.index(False)
    assert all(verdicts[:first_bad]) and not any(verdicts[first_bad:])
    assert g.since_accept == len(verdicts) - first_bad > 0
    back = Feedback(q=q + 0.01, received=t + 0.1)  # agrees with the reference again
    assert g.check(back) is None


# ------------------------------------------------------------------ reference limiter
def test_reference_limiter_bounds_speed_and_acceleration_of_any_input(arm):
    """Whatever is asked (random hostile targets, NaN-free), the streamed steps obey
    |d| <= v T and |d_k| <= |d_{k-1}| + a T^2 (braking free). Fails when the limiter
    measures against the request instead of its own previous value."""
    s = SafetyConfig().resolved(arm)
    lim = ReferenceLimiter(s)
    q0 = arm.q_home.copy()
    lim.reset(q0)
    rng = np.random.default_rng(0)
    T = s.period
    sent = [q0]
    for k in range(400):
        target = q0 + rng.normal(0, 0.5, 7) * (k % 3 != 0)
        q, _ = lim.limit(target)
        sent.append(q)
    d = np.diff(np.array(sent), axis=0)
    assert np.all(np.abs(d) <= s.max_speed * T + 1e-15)
    grow = np.abs(d[1:]) - np.abs(d[:-1])
    assert np.all(grow <= s.max_acceleration * T * T + 1e-15)
    reversal = np.sign(d[1:]) * np.sign(d[:-1]) < 0
    bound = np.broadcast_to(s.max_acceleration * T * T, d[1:].shape)
    assert reversal.any() and np.all(np.abs(d[1:][reversal]) <= bound[reversal] + 1e-15)
    # braking to rest is never limited
    q, cut = lim.limit(sent[-1])
    assert np.array_equal(q, sent[-1]) and not cut.any()
    with pytest.raises(NonFiniteOutputError):
        lim.limit(np.full(7, np.nan))


def test_reference_limiter_caps_the_speed_in_both_directions_for_a_distant_target(arm):
    """A constant target 10 rad below the start for 60 cycles, then 10 rad above it for 120:
    the reference accelerates until the speed bound and stays on it, so every step obeys
    |d| <= v T in both directions, every joint, and the bound is actually reached both ways
    (the random targets of the test above never push the speed to the bound downwards).
    Fails when either side of the speed bound (-v T or +v T) is dropped from the limiter."""
    s = SafetyConfig(max_acceleration=100.0).resolved(arm)  # v reached in <= 9 cycles
    T = s.period
    lim = ReferenceLimiter(s)
    q0 = arm.q_home.copy()
    lim.reset(q0)
    sent = [q0]
    for target, cycles in ((q0 - 10.0, 60), (q0 + 10.0, 120)):
        for _ in range(cycles):
            q, _ = lim.limit(target)
            sent.append(q)
    d = np.diff(np.array(sent), axis=0)
    bound = s.max_speed * T
    assert np.all(np.abs(d) <= bound * (1 + 1e-12)), np.abs(d).max(axis=0) / bound
    down, up = d[:60], d[60:]
    assert np.allclose(down[-10:], -bound, rtol=1e-12, atol=0)  # at the bound downwards, every joint
    assert np.allclose(up[-10:], bound, rtol=1e-12, atol=0)  # and upwards after the reversal
    assert np.all(down <= 0) and np.all(np.diff(up, axis=0) >= -1e-15)  # monotone: no overshoot


# ------------------------------------------------------------------ watchdog, defaults
def test_watchdog_holds_after_hold_after_stops_after_stop_after_and_resumes_on_feed():
    """Deterministic (no clock): fails when the hold threshold is 10x late, or stop/hold
    are swapped."""
    wd = Watchdog(hold_after=0.008, stop_after=1.0)
    wd.feed(10.0)
    assert wd.check(10.007) == "running"
    assert wd.check(10.009) == "hold"
    assert wd.next_deadline() == pytest.approx(11.0)
    wd.feed(10.010)
    assert wd.resume(10.011) and wd.state == "running"
    assert wd.check(10.017) == "running" and wd.check(10.019) == "hold"
    assert wd.check(11.0) == "hold"
    assert wd.check(11.0101) == "stopped"
    wd.feed(11.02)
    assert not wd.resume(11.02) and wd.check(11.02) == "stopped"  # a stop is final



def test_a_stopped_watchdog_stays_stopped_whatever_comes_later():
    """A stop is final also for check() and hold(): later checks (with or without fresh
    feedback) never turn "stopped" back into "hold". Fails when check() moves any state
    past hold_after into "hold"."""
    wd = Watchdog(hold_after=0.008, stop_after=1.0)
    wd.feed(0.0)
    assert wd.check(1.01) == "stopped"
    for t in (1.02, 2.0, 100.0):
        assert wd.check(t) == "stopped"
    wd.hold()
    assert wd.state == "stopped"
    wd.feed(100.0)
    assert wd.check(100.009) == "stopped" and wd.check(100.5) == "stopped" and not wd.resume(100.5)


def test_a_reference_speed_above_the_robots_joint_limits_is_refused(arm):
    """max_speed may be at most the arm's own joint speed limits (the gate's band assumes
    the arm cannot move faster than that): exactly the limits pass, 1 % more is refused,
    per joint. Fails when the bound is loosened."""
    assert np.array_equal(SafetyConfig(max_speed=arm.velocity_limit).resolved(arm).max_speed, arm.velocity_limit)
    for factor in (1.01, 1.5, 2.0):
        with pytest.raises(InvalidInputError, match="max_speed: expected at most the robot's joint speed limits"):
            SafetyConfig(max_speed=factor * arm.velocity_limit).resolved(arm)
    one = arm.velocity_limit.copy()
    one[3] *= 1.01
    with pytest.raises(InvalidInputError, match="max_speed"):
        SafetyConfig(max_speed=one).resolved(arm)

def test_safety_defaults_are_pinned(arm):
    """The defaults the docs and the CLI promise (every other test passes them explicitly)."""
    cfg = SafetyConfig()
    assert dataclasses.asdict(cfg) == {
        "period": 0.004, "hold_after": None, "stop_after": 1.0, "resume_after_hold": True, "max_speed": None,
        "max_acceleration": 10.0, "joint_margin": 0.05, "tracking_limit": 0.1, "start_tolerance": 0.05,
        "start_max_speed": 0.02, "start_samples": 5, "start_timeout": 2.0, "start_max_gap": None,
        "feedback_limit_tolerance": 0.02, "stop_hold_time": 0.1, "plausibility_margin": 0.01,
        "implausible_window": 0.05, "max_conflicts": 3, "feedback_burst": 4, "feedback_rate_margin": 1.5,
        "max_implausible": 10, "implausible_memory": 1.0, "resume_packets": 5, "force_range": 500.0,
        "torque_range": 50.0, "force_rate": 25_000.0, "torque_rate": 2_500.0,
    }
    r = cfg.resolved(arm)
    assert r.hold_after == 0.008  # two periods
    assert r.start_max_gap == 0.02  # five periods
    assert np.array_equal(r.max_speed, 0.5 * arm.velocity_limit)
    assert np.array_equal(r.tracking_limit, np.full(7, 0.1))
    assert np.array_equal(r.lower, arm.lower + 0.05) and np.array_equal(r.upper, arm.upper - 0.05)


# ------------------------------------------------------------------ the loop, corrupted feedback
def test_nan_feedback_stops_the_loop_with_feedback_limit(arm, policy):
    """The loop's own check (a transport that does not validate): NaN joints end the run
    at once as a safety stop. Fails when the check is `(q < lo) | (q > hi)`."""

    def edit(n, fb):
        if n > 30:
            fb.q = fb.q.copy()
            fb.q[2] = np.nan
        return fb

    sim = SimulatedArm(arm)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(sim), edit))
    loop.start(q_expected=arm.q_home)
    res = loop.run(duration=2.0, handle_sigint=False)
    assert res.reason == "feedback_limit" and not res.clean
    assert "feedback_limit" in loop.log.kinds()
    assert np.isfinite(loop.last_command[0]).all()


def test_a_corrupted_in_limit_packet_does_not_move_the_reference(arm, policy):
    """Joint 1 + 0.5 rad in one packet moved the reference 0.31 rad in one
    cycle. Now it is rejected (implausible_motion) and no streamed step exceeds v T.
    Fails when the gate is removed or the limiter measures against the measurement."""
    sent = []
    sim = SimulatedArm(arm)
    inner = MuJoCoEGMTransport(sim)
    real_send = inner.send_reference

    def send(q, qd):
        sent.append(np.array(q))
        return real_send(q, qd)

    inner.send_reference = send

    def edit(n, fb):
        if n in (40, 41, 80):
            fb.q = fb.q.copy()
            fb.q[0] += 0.5
        return fb

    loop = ImpedanceLoop(controller(arm, policy), Tamper(inner, edit), safety=SafetyConfig(hold_after=0.05))
    q_start = loop.start(q_expected=arm.q_home).q
    res = loop.run(max_cycles=150, handle_sigint=False)
    assert res.reason == "cycles" and res.clean
    assert loop.gate.implausible == 3
    assert [e.data["reason"] for e in loop.log.of_kind("packet_rejected")] == ["implausible_motion"] * 3
    d = np.abs(np.diff(np.array([q_start] + sent), axis=0))
    assert np.all(d <= loop.safety.max_speed * loop.period + 1e-12)
    assert np.abs(sent[-1] - sim.q).max() < 0.02  # the reference stayed with the real arm


def test_a_measurement_that_drags_away_holds_then_stops_as_implausible(arm, policy):
    """Feedback that walks away from the reference at a physically possible speed (a
    forger dragging the arm): the reference follows at most at the speed limit, the
    disagreement exceeds the tracking limit, the gate rejects, the loop holds and stops
    with "implausible_feedback". Fails without the tracking check of the gate."""
    offset = np.zeros(7)

    def edit(n, fb):
        if n > 25:
            offset[0] += 0.9 * arm.velocity_limit[0] * 0.004
        fb.q = fb.q + offset
        return fb

    sim = SimulatedArm(arm)
    safety = SafetyConfig(stop_after=0.3, tracking_limit=0.05)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(sim), edit), safety=safety)
    loop.start(q_expected=arm.q_home)
    res = loop.run(duration=3.0, handle_sigint=False)
    assert res.reason == "implausible_feedback" and not res.clean
    kinds = loop.log.kinds()
    assert "hold" in kinds and kinds.index("hold") < len(kinds) - 1
    # the reference moved at most at the speed limit until the gate rejected (about 0.2 s
    # here: the real arm follows its reference, so the offset grows only at its own rate)
    first = loop.log.of_kind("packet_rejected")[0].t
    assert abs(sim.q[0] - arm.q_home[0]) < loop.safety.max_speed[0] * first + 0.1 < 0.6


@pytest.mark.parametrize("missing", ["motors_on", "rapid_running", "mci_state"])
def test_feedback_without_robot_state_is_refused_at_start(arm, policy, missing):
    """Feedback without motor / RAPID / EGM state was treated as running."""

    def edit(n, fb):
        setattr(fb, missing, None)
        return fb

    sim = SimulatedArm(arm)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(sim), edit))
    with pytest.raises(StartRefused) as info:
        loop.start(q_expected=arm.q_home)
    assert info.value.reason == "robot_state_unknown"
    assert {"motors_on": "motorState", "rapid_running": "rapidExecState", "mci_state": "mciState"}[missing] in str(
        info.value)


@pytest.mark.parametrize("field, value, reason", [
    ("motors_on", False, "motors_off"),
    ("rapid_running", False, "rapid_stopped"),
    ("mci_state", "stopped", "egm_not_running"),
    ("mci_state", "error", "egm_not_running"),
])
def test_a_robot_that_is_not_running_is_refused_at_start(arm, policy, field, value, reason):
    """Feedback that states the motors are off, RAPID is stopped or EGM (MCI) is stopped or
    in error, from the first packet on: start refuses with that reason and streams
    nothing (the loopback test sets MCI "stopped" only mid-run). Each case fails when its
    start check is removed, or (MCI) when "stopped" is accepted at start."""

    def edit(n, fb):
        setattr(fb, field, value)
        return fb

    sim = SimulatedArm(arm)
    transport = Tamper(MuJoCoEGMTransport(sim), edit)
    sent = []
    transport.send_reference = lambda q, qd: sent.append(q)
    loop = ImpedanceLoop(controller(arm, policy), transport)
    with pytest.raises(StartRefused) as info:
        loop.start(q_expected=arm.q_home)
    assert info.value.reason == reason
    assert loop.log.of_kind("start_refused")[-1].data["reason"] == reason
    assert not loop.started and loop.last_command is None and sent == []


def test_torque_mode_stops_at_the_joint_limit(arm, policy):
    """Torque mode has no virtual model: measured joints inside joint_margin of a limit
    stop the loop (feedback_limit). Fails when that stop is removed."""
    shift = np.zeros(7)

    def edit(n, fb):
        if n > 20:
            shift[1] -= 0.0005  # the measured joint walks toward its lower limit at 0.5 rad/s
        fb.q = fb.q + shift
        return fb

    q0 = arm.q_home.copy()
    q0[1] = arm.lower[1] + 0.05 + 0.01  # 1 cm inside the soft limit
    sim = SimulatedArm(arm, q0=q0)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoTorqueTransport(sim), edit), mode="torque",
                         safety=SafetyConfig(period=0.001, hold_after=0.01))
    loop.start()
    res = loop.run(duration=1.0, handle_sigint=False)
    assert res.reason == "feedback_limit" and not res.clean
    ev = loop.log.of_kind("joint_limit")
    assert ev and "torque mode" in ev[0].message
    # stopped at the soft limit, not later by the hard-limit check on the measurement
    assert arm.lower[1] < loop.last_feedback.q[1] < arm.lower[1] + loop.safety.joint_margin
    assert "feedback_limit" not in loop.log.kinds()


# ------------------------------------------------------------------ binding
@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.10"])
def test_a_non_loopback_bind_requires_robot_ip(host):
    """Binding every interface without --robot-ip let the first sender own the
    session. Refused before any socket is bound."""
    with pytest.raises(InvalidInputError, match="robot_ip: required"):
        EGMSession(0, host=host)
    with pytest.raises(InvalidInputError, match="robot_ip: expected an IP"):
        EGMSession(0, host="127.0.0.1", robot_ip="not-an-ip")


# ------------------------------------------------------------------ the loop and implausible feedback
def _recording(inner):
    sent = []
    real_send = inner.send_reference

    def send(q, qd):
        sent.append(np.array(q))
        return real_send(q, qd)

    inner.send_reference = send
    return sent


def _holds(loop, reason):
    return [e for e in loop.log.of_kind("hold") if e.data.get("reason") == reason]


def test_a_run_of_implausible_packets_holds_then_stops(arm, policy):
    """A run of corrupted packets (joint 1 + 0.5 rad) shorter than hold_after used to
    leave no trace: the good ones after it fed the watchdog and the loop ran on. Now the
    first rejection holds and the tenth within implausible_memory stops the loop with
    "implausible_feedback". Fails without the count."""

    def edit(n, fb):
        if 30 < n <= 45:
            fb.q = fb.q.copy()
            fb.q[0] += 0.5
        return fb

    inner = MuJoCoEGMTransport(SimulatedArm(arm))
    sent = _recording(inner)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(inner, edit), safety=SafetyConfig(hold_after=0.05))
    q_start = loop.start(q_expected=arm.q_home).q
    res = loop.run(max_cycles=400, handle_sigint=False)
    assert res.reason == "implausible_feedback" and not res.clean
    assert loop.gate.implausible == loop.safety.max_implausible
    hold = _holds(loop, "implausible_feedback")
    first_reject = loop.log.of_kind("packet_rejected")[0]
    assert hold and hold[0].t == first_reject.t  # held at the first one
    assert np.abs(np.array(sent) - q_start).max() < 0.05  # the corruption never moved the reference


def test_two_interleaved_streams_in_the_loop_stop_it_as_a_conflict(arm, policy):
    """Every other packet 0.5 rad away: two alternating streams, one rejected while the
    other passes; a session_conflict stop (fails when alternations are not counted)."""

    def edit(n, fb):
        if n > 30 and n % 2:
            fb.q = fb.q.copy()
            fb.q[0] += 0.5
        return fb

    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(SimulatedArm(arm)), edit),
                         safety=SafetyConfig(hold_after=0.05))
    loop.start(q_expected=arm.q_home)
    res = loop.run(max_cycles=400, handle_sigint=False)
    assert res.reason == "session_conflict" and not res.clean
    assert loop.gate.conflicts == loop.safety.max_conflicts and loop.gate.implausible < loop.safety.max_implausible


def test_one_implausible_packet_holds_and_resumes_after_good_packets(arm, policy):
    def edit(n, fb):
        if n == 40:
            fb.q = fb.q.copy()
            fb.q[2] -= 0.4
        return fb

    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(SimulatedArm(arm)), edit),
                         safety=SafetyConfig(hold_after=0.05))
    loop.start(q_expected=arm.q_home)
    res = loop.run(max_cycles=150, handle_sigint=False)
    assert res.reason == "cycles" and res.clean
    kinds = loop.log.kinds()
    i_hold = kinds.index("hold")
    assert _holds(loop, "implausible_feedback") and "resume" in kinds[i_hold:]
    # resumed only after resume_packets plausible packets: that many cycles streamed a hold
    assert loop.log.of_kind("resume")[0].t - loop.log.of_kind("hold")[0].t >= \
        (loop.safety.resume_packets - 1) * loop.period - 1e-9



def test_isolated_implausible_packets_spread_over_time_do_not_stop_the_loop(arm, policy):
    """max_implausible counts the rejections within implausible_memory s, not since start:
    one corrupted packet every 60 cycles (0.24 s apart) with implausible_memory 0.2 s and
    max_implausible 3 holds and resumes each time and runs to the end (six rejections in
    all); three within the memory still stop it. Fails when the stop counts every
    rejection since start."""

    def every_60th(n, fb):
        if n > 30 and n % 60 == 0:
            fb.q = fb.q.copy()
            fb.q[2] -= 0.4
        return fb

    safety = SafetyConfig(hold_after=0.05, implausible_memory=0.2, max_implausible=3)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(SimulatedArm(arm)), every_60th),
                         safety=safety)
    loop.start(q_expected=arm.q_home)
    res = loop.run(max_cycles=400, handle_sigint=False)
    assert res.reason == "cycles" and res.clean, loop.log.kinds()[-5:]
    assert loop.gate.implausible >= 6 and len(_holds(loop, "implausible_feedback")) == loop.gate.implausible

    def three_close(n, fb):
        if n in (60, 70, 80):
            fb.q = fb.q.copy()
            fb.q[2] -= 0.4
        return fb

    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(SimulatedArm(arm)), three_close),
                         safety=safety)
    loop.start(q_expected=arm.q_home)
    res = loop.run(max_cycles=400, handle_sigint=False)
    assert res.reason == "implausible_feedback" and loop.gate.implausible == 3

@pytest.mark.parametrize("value", [1e300, 1e30, np.nan, np.inf, 600.0])
def test_an_implausible_force_reading_never_reaches_the_admittance(arm, policy, value):
    """One packet with the exact joints and force z = 1e300 N swung the joints by
    up to 171 deg through the 30 Hz low-pass (1e30 N: 39 deg). The reading is rejected
    (implausible_force), the filtered wrench never sees it, the loop holds and resumes; ten
    of them stop it. Fails when the force check is removed."""

    def edit(n, fb):
        if n == 40 or (n >= 100 and n % 3 == 0):
            fb.force = np.array([0.0, 0.0, value, 0.0, 0.0, 0.0])
        return fb

    sim = SimulatedArm(arm, force_sensor=True)
    inner = MuJoCoEGMTransport(sim)
    sent = _recording(inner)
    loop = ImpedanceLoop(controller(arm, policy, offset=(0.0, 0.0, 0.0)), Tamper(inner, edit),
                         safety=SafetyConfig(hold_after=0.05))
    q_start = loop.start(q_expected=arm.q_home).q
    wrench = []
    res = loop.run(max_cycles=2000, handle_sigint=False, on_cycle=lambda lp: wrench.append(lp.virtual.wrench.copy()))
    assert res.reason == "implausible_feedback" and not res.clean
    rejected = [e.data["reason"] for e in loop.log.of_kind("packet_rejected")]
    assert set(rejected) == {"implausible_force"} and len(rejected) == loop.safety.max_implausible
    assert _holds(loop, "implausible_feedback") and "resume" in loop.log.kinds()  # the first one alone: held, resumed
    assert np.isfinite(wrench).all() and np.abs(wrench).max() < 1.0  # no contact: the real wrench is ~0
    assert np.degrees(np.abs(np.array(sent) - q_start).max()) < 2.0


def test_feedback_that_disagrees_with_the_reference_does_not_feed_the_watchdog(arm, policy):
    """A measurement dragged away at a physically possible speed is accepted for
    implausible_window s before the gate rejects it; it fed the watchdog meanwhile (here
    the window is 10 s, so the gate never rejects it). Now only packets that agree with the
    streamed reference feed it: the loop holds and stops stop_after s later. Fails when
    every accepted packet feeds the watchdog (the loop then holds for ever)."""
    offset = np.zeros(7)

    def edit(n, fb):
        if n > 25:
            offset[0] -= 0.4 * arm.velocity_limit[0] * 0.004
        fb.q = fb.q + offset
        return fb

    loop = ImpedanceLoop(controller(arm, policy), Tamper(MuJoCoEGMTransport(SimulatedArm(arm)), edit),
                         safety=SafetyConfig(hold_after=0.012, stop_after=0.15, tracking_limit=0.05,
                                             implausible_window=10.0))
    loop.start(q_expected=arm.q_home)
    res = loop.run(duration=3.0, handle_sigint=False)
    assert res.reason == "implausible_feedback" and not res.clean
    assert loop.log.of_kind("packet_rejected") == []  # the gate never rejected a packet
    stop = [e for e in loop.log.of_kind("stop") if "disagreed with the streamed reference" in e.message]
    assert stop and 0.15 < stop[0].data["late"] <= 0.15 + 2 * loop.period


def test_every_reply_obeys_the_acceleration_bound_the_tracking_clamp_included(arm, policy):
    """The tracking clamp could change the streamed speed at once (0 to the speed
    limit in one reply, 46x the acceleration bound) to follow feedback. Every streamed step
    now obeys min(d_prev, 0) - a T^2 <= d <= max(d_prev, 0) + a T^2, and where the clamp
    wanted more the loop held. Fails with the clamp exception back in the limiter."""
    offset = np.zeros(7)

    def edit(n, fb):
        if 25 < n < 60:
            offset[0] -= 0.9 * arm.velocity_limit[0] * 0.004  # the arm pushed back fast
        fb.q = fb.q + offset
        return fb

    inner = MuJoCoEGMTransport(SimulatedArm(arm))
    sent = _recording(inner)
    safety = SafetyConfig(hold_after=0.05, tracking_limit=0.05, implausible_window=0.2)
    loop = ImpedanceLoop(controller(arm, policy), Tamper(inner, edit), safety=safety)
    q_start = loop.start(q_expected=arm.q_home).q
    loop.run(max_cycles=300, handle_sigint=False)
    assert "tracking_limit" in loop.log.kinds()  # the clamp acted
    assert _holds(loop, "tracking_deficit")  # and wanted more than the bound gives
    d = np.diff(np.array([q_start, q_start] + sent), axis=0)  # starts from rest
    growth = loop.safety.max_acceleration * loop.period ** 2
    prev, cur = d[:-1], d[1:]
    assert np.all(cur <= np.maximum(prev, 0.0) + growth + 1e-12)
    assert np.all(cur >= np.minimum(prev, 0.0) - growth - 1e-12)
    assert np.all(np.abs(cur) <= loop.safety.max_speed * loop.period + 1e-12)
