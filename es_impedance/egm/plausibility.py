"""Trust nothing the wire says: plausibility of feedback and a rate limit on the reference.

EGM is unauthenticated UDP. A corrupted or forged packet that decodes cleanly and carries
in-limit joints must still not steer the arm. Two pieces enforce that:

:class:`FeedbackGate` (before a packet is trusted). Every packet from the robot's address
is judged against real elapsed time on the receive clock (the kernel's arrival stamp where
the platform has one), never one packet at a time. With t the packet's arrival time, T the
control period (the robot's EGM cycle), v the robot's joint speed limits (rad/s), m the
``plausibility_margin`` (rad) and J = T the arrival jitter allowed:

    implausible_rate      more packets than the robot sends: a budget of
                          ``feedback_burst`` packets refilled at ``feedback_rate_margin``
                          packets per period (the robot sends one); every decoded packet
                          spends one, whatever the verdict on its contents
    implausible_motion    q outside the band every accepted packet (q_h, t_h) since the
                          last reset allows,
                              max_h (q_h - v (t - t_h)) - v J - m  <=  q  <=  min_h (q_h + v (t - t_h)) + v J + m
                          (the slack v J + m is granted once, not once per packet: a volley
                          of 40 packets in 0.4 ms moves the band by 0.4 ms of motion)
    implausible_tracking  |q - q_ref| > tracking_limit + m  for any joint, continuously for
                          longer than ``implausible_window`` s (a position-controlled arm
                          follows its reference; q_ref is the last streamed reference)
    implausible_force     measuredForce (when the loop uses it) outside the sensor's rated
                          range (``force_range`` N per force component, ``torque_range`` N m
                          per moment component) or changed faster than ``force_rate`` N/s /
                          ``torque_rate`` N m/s since the last accepted reading (NaN and inf
                          fail both; a bit flip that makes 5 N into 3e231 N is this case)

The band is kept as two running extrema (O(nq) per packet; one compiled call each for the
check and the update, :mod:`es_impedance.egm.gate_kernel`). Rejected packets never move it
and are never fed to the watchdog; each is counted: the loop holds at the first one and
resumes only after ``resume_packets`` accepted packets, and ``max_implausible`` of them
within ``implausible_memory`` s stop it ("implausible_feedback"). Two interleaved streams
(one rejected for its motion while the other passes, alternating within
``ALTERNATION_PERIODS`` periods) count as :attr:`FeedbackGate.conflicts`, which stop the loop
as "session_conflict" like two packets with one sequence number and different joints.
:meth:`FeedbackGate.agrees` says whether accepted joints are consistent with the reference
the controller sent (within ``tracking_limit`` + m): only such packets feed the watchdog.

What this cannot see: a forger that has the robot's address to itself (the robot's own
packets suppressed) and moves the joints no faster than the arm could, while agreeing with
the reference. Against that only network isolation helps.

:class:`ReferenceLimiter` (before anything is sent). Every reference streamed is limited
against the previously streamed one, never only against a measurement. With d_k the
per-joint step q_k - q_{k-1}, v the speed limit and a the acceleration limit:

    |d_k| <= v T                                                  (speed)
    min(d_{k-1}, 0) - a T^2  <=  d_k  <=  max(d_{k-1}, 0) + a T^2  (speed grows at most
                                                                    by a; braking is free)

for every reply, without exception: the tracking clamp (which moves the reference toward
the measured joints) obeys the same bounds, so feedback can make the streamed speed grow
by at most a T per cycle. Braking to rest is never limited (a stop must always be
possible); a reversal is an acceleration from rest and is limited. Where the clamp wanted
more than the bounds allow, the reference is left farther from the measurement than the
tracking limit; the next packets then disagree with the reference, do not feed the
watchdog, and the loop holds (braking, the clamp following at the acceleration bound)
until the arm and the reference agree again.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..exceptions import InvalidInputError, NonFiniteOutputError
from .gate_kernel import band_commit, band_violation
from .safety import ResolvedSafety

__all__ = ["FeedbackGate", "ReferenceLimiter", "ALTERNATION_PERIODS"]

#: two motion rejections this many periods apart with an accepted packet between them are
#: an alternation of two streams (a conflict)
ALTERNATION_PERIODS = 5


class FeedbackGate:
    """Plausibility check of feedback packets (see the module docstring).

    ``check(fb)`` registers the packet's arrival (it spends one packet of the rate budget)
    and returns None (plausible) or ``(reason, message)``; it changes nothing else.
    ``commit(fb)`` records an accepted packet (the session calls it after its own sequence
    check passed) and ``reject(reason)`` counts a rejection. ``reference`` is the last
    streamed reference (rad, set by the loop; None: no tracking check, e.g. torque mode).
    ``check_force`` (set by the loop when the virtual model uses the measured wrench)
    turns on the force checks. Times are ``fb.received`` (s, the session's receive clock).

    Counters: :attr:`implausible` (rejected here in total), :attr:`since_accept` (since the
    last accepted packet), :attr:`streak` (accepted since the last rejection),
    :attr:`conflicts` (alternations of an accepted and a rejected stream).
    """

    def __init__(self, safety: ResolvedSafety, velocity_limit, packet_period: float | None = None) -> None:
        """``packet_period``: the robot's feedback period (s) where it differs from the
        control period (a 1 kHz torque interface); default ``safety.period``."""
        self.speed = np.asarray(velocity_limit, dtype=np.float64).copy()
        self.margin = safety.plausibility_margin
        self.period = safety.period
        self.slack = self.speed * safety.period + safety.plausibility_margin  # v J + m, granted once
        self.tracking = safety.tracking_limit
        self.window = safety.implausible_window
        self.burst = float(safety.feedback_burst)
        self.packet_period = safety.period if packet_period is None else float(packet_period)
        if not (self.packet_period > 0.0 and np.isfinite(self.packet_period)):
            raise InvalidInputError(f"packet_period: expected a period > 0 (s), got {packet_period!r}")
        self.refill = safety.feedback_rate_margin / self.packet_period  # packets per second
        self.force_limit = np.array([safety.force_range] * 3 + [safety.torque_range] * 3)
        self.force_rate = np.array([safety.force_rate] * 3 + [safety.torque_rate] * 3)
        self._limit_list, self._rate_list = self.force_limit.tolist(), self.force_rate.tolist()
        self._agree = None if self.tracking is None else self.tracking + self.margin  # rad, per joint
        self._no_reference = np.zeros(0)
        self.memory = safety.implausible_memory
        self.check_force = False
        self.reference: np.ndarray | None = None
        self.implausible = 0  # packets rejected here in total
        self.conflicts = 0  # alternations of two streams
        self._times: deque = deque()  # arrival times of the recent rejections (implausible_memory)
        self.reset()

    def reset(self, fb=None) -> None:
        """Forget the history; with ``fb``: it becomes the only accepted packet. The rate
        budget is full again; the counters of rejections in total are kept."""
        self.last_q: np.ndarray | None = None
        self.last_t: float | None = None
        self.last_force: np.ndarray | None = None
        self.last_force_t: float | None = None
        self._last_force_list: list | None = None
        self._hi: np.ndarray | None = None  # min_h (q_h - v t_h): the band's upper edge is this + v t + slack
        self._lo: np.ndarray | None = None  # max_h (q_h + v t_h)   (times t - t0: rounding stays ~1e-15 rad)
        self._t0: float | None = None
        self._t_seen: float | None = None  # latest arrival time seen (accepted or not)
        self._tokens = self.burst
        self._t_tokens: float | None = None
        self._disagree_since: float | None = None
        self._last_motion_reject: float | None = None
        self._accepted_since_reject = 0
        self.since_accept = 0
        self.streak = 0
        if fb is not None:
            self._arrive(float(fb.received))
            self.commit(fb)

    # ------------------------------------------------------------------ arrivals
    def _arrive(self, t: float) -> bool:
        """Spend one packet of the rate budget at time t; False when it is empty."""
        if self._t_tokens is not None:
            self._tokens = min(self.burst, self._tokens + max(0.0, t - self._t_tokens) * self.refill)
        self._t_tokens = t if self._t_tokens is None else max(t, self._t_tokens)
        if self._t_seen is None or t > self._t_seen:
            self._t_seen = t
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def band(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper) joints (rad) the accepted packets allow at time t (s), or None
        before the first accepted packet."""
        if self._hi is None:
            return None
        reach = self.speed * (t - self._t0)
        return self._lo - reach - self.slack, self._hi + reach + self.slack

    def check(self, fb) -> tuple[str, str] | None:
        t = float(fb.received)
        if not self._arrive(t):
            return ("implausible_rate",
                    f"more packets than the robot's EGM rate: {self.burst:g} at once and "
                    f"{self.refill * self.packet_period:g} per {1e3 * self.packet_period:g} ms period allowed; this one "
                    "arrived with the budget spent")
        q = fb.q
        t_band = max(t, self._t_seen)
        if self._hi is not None and band_violation(q, self._hi, self._lo, self.speed, self.slack,
                                                   t_band - self._t0) >= 0:  # NaN included
            lo, hi = self.band(t_band)
            dt = max(0.0, t - self.last_t)
            jump = np.abs(q - self.last_q)
            room = np.where(q >= self.last_q, hi - self.last_q, self.last_q - lo)
            i = int(np.argmax(np.where(np.isfinite(jump), jump - room, np.inf)))
            return ("implausible_motion",
                    f"joint {i} moved {jump[i]:.4f} rad in {1e3 * dt:.1f} ms since the last accepted packet "
                    f"(physically at most {room[i]:.4f} rad, judged against every accepted packet)")
        if self.tracking is not None and self.reference is not None and self._disagree_since is not None:
            err = np.abs(q - self.reference)
            if not (err <= self.tracking + self.margin).all() and t - self._disagree_since > self.window:
                i = int(np.argmax(np.where(np.isfinite(err), err - self.tracking, np.inf)))
                return ("implausible_tracking",
                        f"joint {i} is {err[i]:.4f} rad from the streamed reference (tracking limit "
                        f"{self.tracking[i]:.4f} rad) for {1e3 * (t - self._disagree_since):.0f} ms "
                        f"(a position-controlled arm follows its reference within {1e3 * self.window:.0f} ms)")
        if self.check_force and fb.force is not None:
            why = self._force_verdict(np.asarray(fb.force, dtype=np.float64), t)
            if why is not None:
                return ("implausible_force", why)
        return None

    def _force_verdict(self, w: np.ndarray, t: float) -> str | None:
        """None when the six values are within the rated range and rate, else why not
        (plain floats: six values cost less than the numpy calls would)."""
        names = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
        values = w.tolist()
        limits = self._limit_list
        for i in range(6):
            if not -limits[i] <= values[i] <= limits[i]:  # also NaN and inf
                return (f"measuredForce {names[i]} = {values[i]:.6g} is outside the sensor's rated range "
                        f"+-{limits[i]:g} {'N' if i < 3 else 'N m'}")
        last = self._last_force_list
        if last is not None:
            dt = max(0.0, t - self.last_force_t)
            span = dt + self.period
            rates = self._rate_list
            for i in range(6):
                step = abs(values[i] - last[i])
                if step > rates[i] * span:
                    return (f"measuredForce {names[i]} changed by {step:.6g} {'N' if i < 3 else 'N m'} in "
                            f"{1e3 * dt:.1f} ms (a sensor's reading changes at most {rates[i] * span:.6g} in that "
                            "time)")
        return None

    def commit(self, fb) -> None:
        t = float(fb.received)
        q = np.array(fb.q, dtype=np.float64)
        if self._hi is None:
            self._t0 = t
            self._hi, self._lo = q.copy(), q.copy()
        ref = self._no_reference if self.reference is None or self._agree is None else self.reference
        agrees = band_commit(q, self._hi, self._lo, self.speed, t - self._t0, ref,
                             self._no_reference if self._agree is None else self._agree)
        self.last_q, self.last_t = q, t
        if self._t_seen is None or t > self._t_seen:
            self._t_seen = t
        if fb.force is not None and self.check_force:
            self.last_force, self.last_force_t = np.array(fb.force, dtype=np.float64), t
            self._last_force_list = self.last_force.tolist()
        self.since_accept = 0
        self.streak += 1
        self._accepted_since_reject += 1
        if self._agree is not None and self.reference is not None:
            if agrees:
                self._disagree_since = None
            elif self._disagree_since is None:
                self._disagree_since = t

    def reject(self, reason: str = "implausible", t: float | None = None) -> None:
        """Count a rejected packet (``reason`` its key, ``t`` its arrival time, default the
        latest seen). A motion rejection within ALTERNATION_PERIODS periods of the previous
        one, with an accepted packet between them, is an alternation of two streams."""
        t = self._t_seen if t is None else float(t)
        self.implausible += 1
        self.since_accept += 1
        self.streak = 0
        if t is not None:
            self._times.append(t)
            if reason == "implausible_motion":
                last = self._last_motion_reject
                if (last is not None and self._accepted_since_reject > 0
                        and t - last <= ALTERNATION_PERIODS * self.period):
                    self.conflicts += 1
                self._last_motion_reject = t
        self._accepted_since_reject = 0

    def recent(self, now: float) -> int:
        """Packets rejected here within the last ``implausible_memory`` s before ``now``."""
        times = self._times
        while times and now - times[0] > self.memory:
            times.popleft()
        return len(times)

    def agrees(self, q) -> bool:
        """Whether joints q (rad) are consistent with the reference the controller sent
        (within tracking_limit + plausibility_margin of it); True without a reference or a
        tracking limit (torque mode)."""
        if self._agree is None or self.reference is None:
            return True
        return bool((np.abs(q - self.reference) <= self._agree).all())


class ReferenceLimiter:
    """Rate limit of the streamed reference against its own previous value (see the
    module docstring). ``limit(q)`` returns the reference to send and whether the limit
    changed it; ``reset(q)`` starts from rest at q."""

    def __init__(self, safety: ResolvedSafety) -> None:
        T = safety.period
        self.period = T
        self.step_max = np.asarray(safety.max_speed, dtype=np.float64) * T
        self.growth = np.asarray(safety.max_acceleration, dtype=np.float64) * T * T
        self.q: np.ndarray | None = None
        self.d = np.zeros_like(self.step_max)

    def reset(self, q) -> None:
        self.q = np.array(q, dtype=np.float64)
        self.d = np.zeros_like(self.step_max)

    def limit(self, q_new) -> tuple[np.ndarray, np.ndarray]:
        """(q_sent, changed): q_sent obeys both limits, whatever asked for q_new (the
        virtual model, a hold, the tracking clamp: no exception); changed[i] where joint i
        was cut by more than 1e-12 rad (rounding of a saturated virtual model is not a cut)."""
        q_new = np.asarray(q_new, dtype=np.float64)
        if not np.isfinite(q_new).all():
            raise NonFiniteOutputError("reference: non-finite joint reference; refusing to stream it")
        if self.q is None:
            raise RuntimeError("ReferenceLimiter.limit: call reset(q) first")
        d = q_new - self.q
        lo = np.maximum(np.minimum(self.d, 0.0) - self.growth, -self.step_max)
        hi = np.minimum(np.maximum(self.d, 0.0) + self.growth, self.step_max)
        dl = np.minimum(np.maximum(d, lo), hi)
        changed = np.abs(dl - d) > 1e-12
        self.q = self.q + dl
        self.d = dl
        return self.q.copy(), changed
