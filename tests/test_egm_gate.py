"""The feedback plausibility gate on its own, deterministically (no network, no clock):
volleys judged against real elapsed time, the rate budget, force plausibility, two
interleaved streams, agreement with the streamed reference.

Every test is exact at the boundary it pins, so a gate made 10x looser (its speed, its
slack, its rate budget or its force range) fails a test here, not only the fuzz test.
"""

import numpy as np
import pytest

pytest.importorskip("abb_robot_client")

import es_impedance as es  # noqa: E402
from es_impedance.egm.gate_kernel import band_commit, band_violation  # noqa: E402
from es_impedance.egm.plausibility import ALTERNATION_PERIODS, FeedbackGate  # noqa: E402
from es_impedance.egm.safety import SafetyConfig  # noqa: E402
from es_impedance.egm.wire import Feedback  # noqa: E402
from es_impedance.exceptions import InvalidInputError  # noqa: E402

T = 0.004


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


def gate(arm, force=False, **safety):
    g = FeedbackGate(SafetyConfig(**safety).resolved(arm), arm.velocity_limit)
    g.check_force = force
    return g


def fb(q, t, force=None):
    return Feedback(q=np.array(q, dtype=np.float64), received=float(t),
                    force=None if force is None else np.array(force, dtype=np.float64))


def offer(g, packet):
    """What a session does with one packet: check, then commit or reject."""
    why = g.check(packet)
    if why is None:
        g.commit(packet)
    else:
        g.reject(why[0], packet.received)
    return why


# ------------------------------------------------------------------ motion against elapsed time
def test_a_volley_moves_the_band_by_its_elapsed_time_not_by_its_packet_count(arm):
    """40 back-to-back packets each moving joint 1 another 0.0225 rad (just inside
    the old per-packet allowance v (dt + T) + m) were accepted one by one: 0.9 rad in
    0.4 ms. Judged against every accepted packet, the volley gains at most
    v (0.4 ms + T) + m. Fails when the slack is granted per packet again."""
    g = gate(arm, feedback_burst=100)  # the rate budget apart: motion alone
    q0 = arm.q_home.copy()
    offer(g, fb(q0, 0.0))
    v = arm.velocity_limit[0]
    accepted = []
    q = q0.copy()
    for k in range(40):
        q = q.copy()
        q[0] += 0.0225
        t = 0.002 + 1e-5 * k
        if offer(g, fb(q, t)) is None:
            accepted.append(q[0] - q0[0])
    assert 0.0225 < v * (0.002 + T) + 0.01  # the first packet is plausible on its own ...
    assert accepted == [pytest.approx(0.0225)]  # ... and it is the only one
    bound = v * (0.002 + 40e-5 + T) + 0.01
    assert max(accepted) <= bound < 2 * 0.0225


def test_motion_is_judged_exactly_at_the_physical_bound(arm):
    """A joint may move v (t - t_h + T) + m from an accepted packet, not more: 0.99 of it
    passes, 1.01 of it fails, for every joint (their speed limits differ). A gate whose
    speed or slack is 10x looser accepts the 1.01 case and fails here."""
    for i in range(arm.nq):
        for dt in (0.0, T, 0.1):
            g = gate(arm, feedback_burst=100)  # four checks at one instant: the rate budget apart
            q0 = arm.q_home.copy()
            offer(g, fb(q0, 0.0))
            allowed = arm.velocity_limit[i] * (dt + T) + 0.01
            for sign in (1.0, -1.0):
                near, far = q0.copy(), q0.copy()
                near[i] += sign * 0.99 * allowed
                far[i] += sign * 1.01 * allowed
                assert g.check(fb(near, dt)) is None, (i, dt, sign)
                why = g.check(fb(far, dt))
                assert why is not None and why[0] == "implausible_motion", (i, dt, sign)
                assert f"joint {i} moved" in why[1]


def test_the_band_is_the_intersection_of_every_accepted_packet(arm):
    """Small steps, each plausible against the packet before, that add up to more than the
    arm can do since an older accepted packet: rejected once the sum leaves the band."""
    g = gate(arm, feedback_burst=100)
    q = arm.q_home.copy()
    offer(g, fb(q, 0.0))
    v = arm.velocity_limit[1]
    step = 0.8 * (v * (0.0005 + T) + 0.01)  # each step inside the per-packet allowance of the old gate
    verdicts = []
    for k in range(1, 6):
        q = q.copy()
        q[1] += step
        verdicts.append(offer(g, fb(q, 0.0005 * k)))
    assert verdicts[0] is None
    assert any(v is not None and v[0] == "implausible_motion" for v in verdicts)
    lo, hi = g.band(0.0025)
    assert hi[1] - arm.q_home[1] <= v * (0.0025 + T) + 0.01 + 1e-12


def test_a_nan_joint_is_implausible(arm):
    g = gate(arm)
    offer(g, fb(arm.q_home, 0.0))
    q = arm.q_home.copy()
    q[4] = np.nan
    assert g.check(fb(q, T))[0] == "implausible_motion"


# ------------------------------------------------------------------ the rate budget
def test_packets_faster_than_the_egm_rate_are_implausible(arm):
    """feedback_burst packets may arrive at once, then one per period / margin: the
    fifth of five simultaneous packets and a steady 2x-rate stream are refused. A budget
    10x larger would accept them."""
    g = gate(arm)  # burst 4, margin 1.5
    q = arm.q_home.copy()
    verdicts = [g.check(fb(q, 1.0)) for _ in range(5)]
    assert verdicts[:4] == [None] * 4 and verdicts[4][0] == "implausible_rate"
    assert g.check(fb(q, 1.0 + T / 1.5 * 0.99)) is not None  # not yet a whole packet refilled
    assert g.check(fb(q, 1.0 + T / 1.5 * 1.01)) is None
    g = gate(arm)
    rejected = [g.check(fb(q, 2.0 + k * T / 2)) is not None for k in range(200)]  # two streams' worth
    assert 0.2 < np.mean(rejected) < 0.3  # 1.5 of 2 packets per period pass, after the burst


def test_the_robots_own_rate_and_a_late_tick_never_spend_the_budget(arm):
    g = gate(arm)
    q = arm.q_home.copy()
    t, rejected = 0.0, 0
    rng = np.random.default_rng(0)
    for k in range(2000):
        t += T if k % 50 else 3 * T  # every 50th tick late, then two packets back to back
        for _ in range(1 if k % 50 else 3):
            rejected += g.check(fb(q, t + rng.uniform(0, 1e-4))) is not None
    assert rejected == 0



def test_an_idle_stretch_banks_no_more_than_the_burst(arm):
    """The budget refills up to ``feedback_burst`` packets and no further: after one second
    without a packet (375 packets' worth of refill at 1.5 per 4 ms), five packets at one
    instant still lose the fifth. Fails when the refill is not capped at the burst (an idle
    stretch would let a volley of hundreds through)."""
    g = gate(arm)  # burst 4, margin 1.5
    q = arm.q_home.copy()
    assert g.check(fb(q, 0.0)) is None
    verdicts = [g.check(fb(q, 1.0)) for _ in range(5)]
    assert verdicts[:4] == [None] * 4 and verdicts[4][0] == "implausible_rate"
    assert g.check(fb(q, 1.0 + T / 1.5 * 1.01)) is None  # refilled at the margin's rate again

# ------------------------------------------------------------------ force plausibility
@pytest.mark.parametrize("force, ok", [
    ([0, 0, 499.0, 0, 0, 0], True), ([0, 0, -499.0, 49.0, 0, 0], True),
    ([0, 0, 1e300, 0, 0, 0], False), ([0, 0, 501.0, 0, 0, 0], False), ([0, -600.0, 0, 0, 0, 0], False),
    ([0, 0, 0, 0, 0, 51.0], False), ([np.nan, 0, 0, 0, 0, 0], False), ([0, 0, 0, np.inf, 0, 0], False),
    ([3e231, 0, 0, 0, 0, 0], False),
])
def test_measured_force_outside_the_rated_range_is_implausible(arm, force, ok):
    """Defaults 500 N / 50 N m per component (the range check alone: the rate is allowed
    ten seconds). A range 10x wider accepts 600 N and 51 N m and fails here."""
    g = gate(arm, force=True)
    offer(g, fb(arm.q_home, 0.0, [0.0] * 6))
    why = g.check(fb(arm.q_home, 10.0, force))
    assert (why is None) == ok, why
    if not ok:
        assert why[0] == "implausible_force" and "rated range" in why[1]


def test_measured_force_that_jumps_faster_than_a_sensor_can_is_implausible(arm):
    g = gate(arm, force=True)  # force_rate 25 kN/s: 100 N per period + 100 N of slack
    offer(g, fb(arm.q_home, 0.0, [5.0, 0, 0, 0, 0, 0]))
    assert g.check(fb(arm.q_home, T, [5.0 + 0.99 * 200.0, 0, 0, 0, 0, 0])) is None
    why = g.check(fb(arm.q_home, T, [5.0 + 1.01 * 200.0, 0, 0, 0, 0, 0]))
    assert why[0] == "implausible_force" and "changed by" in why[1]
    assert g.check(fb(arm.q_home, T, [5.0, 0, 0, 0, 0, 1.01 * 2500 * 2 * T])) is not None
    assert g.check(fb(arm.q_home, 0.02, [250.0, 0, 0, 0, 0, 0])) is None  # the same step after 20 ms: plausible



def test_the_force_rate_is_judged_from_the_last_accepted_reading(arm):
    """The allowed change is force_rate (t - t_last + T) with t_last the time of the last
    accepted reading, not of the first packet: one second into the stream, a 250 N step
    4 ms after the previous reading is implausible (200 N allowed), as it is at the start.
    Fails when the elapsed time is measured from the stream's first packet (after a
    second, 25 kN would be allowed)."""
    g = gate(arm, force=True)
    q = arm.q_home
    offer(g, fb(q, 0.0, [0.0] * 6))
    assert offer(g, fb(q, 1.0, [0.0] * 6)) is None
    why = g.check(fb(q, 1.0 + T, [250.0, 0, 0, 0, 0, 0]))
    assert why is not None and why[0] == "implausible_force" and "changed by 250" in why[1]
    assert g.check(fb(q, 1.0 + T, [190.0, 0, 0, 0, 0, 0])) is None

def test_force_is_not_judged_when_the_loop_does_not_use_it(arm):
    g = gate(arm, force=False)
    offer(g, fb(arm.q_home, 0.0))
    assert g.check(fb(arm.q_home, T, [0, 0, 1e300, 0, 0, 0])) is None


def test_force_settings_are_validated(arm):
    for name in ("force_range", "torque_range", "force_rate", "torque_rate"):
        for bad in (0.0, -1.0, np.nan, np.inf, "500", True):
            with pytest.raises(InvalidInputError, match=name):
                SafetyConfig(**{name: bad}).resolved(arm)
    for name, bad in (("feedback_burst", 0), ("feedback_burst", 2.5), ("max_implausible", 0),
                      ("resume_packets", 0), ("feedback_rate_margin", 0.9)):
        with pytest.raises(InvalidInputError, match=name):
            SafetyConfig(**{name: bad}).resolved(arm)


# ------------------------------------------------------------------ two streams
def test_two_interleaved_streams_are_a_conflict(arm):
    """A genuine stream and a forged one 0.3 rad away, alternating each period: one of
    them is rejected every other packet while the other passes: conflicts. Fails when the
    alternation is not counted."""
    g = gate(arm)
    q = arm.q_home.copy()
    forged = q.copy()
    forged[0] += 0.3
    t = 0.0
    for k in range(12):
        t += T / 2
        offer(g, fb(forged if k % 2 else q, t))
    assert g.conflicts >= 4
    assert g.implausible == 6


def test_isolated_rejections_are_not_a_conflict(arm):
    g = gate(arm)
    q = arm.q_home.copy()
    bad = q + np.r_[0.5, np.zeros(6)]
    t = 0.0
    offer(g, fb(q, t))
    for k in range(200):
        t += T
        offer(g, fb(bad if k % (ALTERNATION_PERIODS + 2) == 0 else q, t))
    assert g.implausible == 29 and g.conflicts == 0
    t += 10 * T
    for k in range(2):  # two corrupted packets in a row: no stream between them
        t += T
        offer(g, fb(bad, t))
    assert g.conflicts == 0


# ------------------------------------------------------------------ agreement, memory, reset
def test_agreement_with_the_streamed_reference(arm):
    g = gate(arm, tracking_limit=0.05, plausibility_margin=0.01)
    assert g.agrees(arm.q_home + 1.0)  # no reference yet (torque mode): nothing to disagree with
    g.reference = arm.q_home.copy()
    assert g.agrees(arm.q_home + 0.0599)
    assert not g.agrees(arm.q_home + np.r_[np.zeros(6), 0.0601])
    assert not g.agrees(arm.q_home + np.r_[np.nan, np.zeros(6)])


def test_recent_counts_rejections_within_the_memory_and_reset_keeps_totals(arm):
    g = gate(arm, implausible_memory=0.5)
    for t in (0.0, 0.1, 0.2, 0.6):
        g.reject("implausible_motion", t)
    assert g.recent(0.6) == 3 and g.recent(0.65) == 2 and g.recent(2.0) == 0
    g.reset(fb(arm.q_home, 3.0))
    assert g.implausible == 4 and g.since_accept == 0 and g.streak == 1
    assert g.check(fb(arm.q_home + 0.5, 3.0 + T))[0] == "implausible_motion"  # the band restarted at the reset


# ------------------------------------------------------------------ the compiled band steps
def test_the_compiled_band_steps_equal_their_numpy_reference():
    """band_violation / band_commit against the formulas of the module docstring, on seeded
    random bands, joints (NaN and inf included) and references."""
    rng = np.random.default_rng(5)
    for _ in range(2000):
        n = 7
        speed, slack = rng.uniform(1, 7, n), rng.uniform(0.01, 0.05, n)
        hi, lo = rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)
        elapsed = float(rng.uniform(0, 0.5))
        q = rng.normal(0, 0.5 * rng.choice([0.01, 0.1, 1.0]), n)
        if rng.random() < 0.1:
            q[int(rng.integers(0, n))] = rng.choice([np.nan, np.inf, -np.inf])
        r = speed * elapsed
        excess = np.maximum(q - (hi + slack + r), (lo - slack - r) - q)
        inside = bool((excess <= 0).all())
        got = band_violation(q, hi, lo, speed, slack, elapsed)
        assert (got < 0) == inside
        if not inside:
            assert got == int(np.argmax(np.where(np.isnan(excess), np.inf, excess)))
        ref, agree = rng.normal(0, 0.1, n), np.full(n, 0.06)
        h2, l2 = hi.copy(), lo.copy()
        ok = band_commit(q, h2, l2, speed, elapsed, ref, agree)
        with np.errstate(invalid="ignore"):
            assert np.array_equal(h2, np.where(q - r < hi, q - r, hi), equal_nan=True)
            assert np.array_equal(l2, np.where(q + r > lo, q + r, lo), equal_nan=True)
        assert ok == bool((np.abs(q - ref) <= agree).all())
        assert band_commit(q, hi.copy(), lo.copy(), speed, elapsed, np.zeros(0), agree)  # no reference
