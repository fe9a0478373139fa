"""Trust nothing the wire says: plausibility of feedback and a rate limit on the reference.

EGM is unauthenticated UDP. A corrupted or forged packet that decodes cleanly and carries
in-limit joints must still not steer the arm. Two pieces enforce that:

:class:`FeedbackGate` (before a packet is trusted). With q the packet's joints (rad),
q_a and t_a the joints and arrival time of the last accepted packet, T the control period,
v_lim the robot's joint speed limits (rad/s) and m the ``plausibility_margin`` (rad):

    implausible_motion    |q - q_a| > v_lim (t - t_a + T) + m        for any joint
                          (a physical arm cannot have moved that far since)
    implausible_tracking  |q - q_ref| > tracking_limit + m            for any joint,
                          continuously for longer than ``implausible_window`` s
                          (a position-controlled arm follows its reference)

q_ref is the last streamed reference. Rejected packets are counted and never fed to the
watchdog, so repeated implausible feedback holds (after ``hold_after``) and then stops
(after ``stop_after``, reason "implausible_feedback").

:class:`ReferenceLimiter` (before anything is sent). Every reference streamed is limited
against the previously streamed one, never only against a measurement. With d_k the
per-joint step q_k - q_{k-1}, v the speed limit and a the acceleration limit:

    |d_k| <= v T                                                  (speed)
    min(d_{k-1}, 0) - a T^2  <=  d_k  <=  max(d_{k-1}, 0) + a T^2  (speed grows at most
                                                                    by a; braking is free)

so no packet, forged or corrupted, moves the reference faster than the speed limit.
Braking to rest is never limited (a stop must always be possible); a reversal is an
acceleration from rest and is limited. One exception to the acceleration bound (never to
the speed bound): a joint that the tracking clamp moved this cycle toward the measured
joints (which passed the gate, so they move no faster than the arm can) may change speed
at once, because in a real contact the clamp must keep up with the arm being pushed
back (the loopback contact tests need it: an acceleration-limited clamp let the reference
run 0.02 rad past the clamp). Everything else the loop streams (the virtual model, holds,
clean stops) speeds up by at most a T^2 per cycle.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import NonFiniteOutputError
from .safety import ResolvedSafety

__all__ = ["FeedbackGate", "ReferenceLimiter"]


class FeedbackGate:
    """Plausibility check of feedback packets (see the module docstring).

    ``check(fb)`` is pure: it returns None or ``(reason, message)``. ``commit(fb)`` records
    an accepted packet (the session calls it after its own sequence check passed), and
    ``reject()`` counts a rejection. ``reference`` is the last streamed reference (rad,
    set by the loop; None: no tracking check, e.g. torque mode)."""

    def __init__(self, safety: ResolvedSafety, velocity_limit) -> None:
        self.speed = np.asarray(velocity_limit, dtype=np.float64).copy()
        self.margin = safety.plausibility_margin
        self.slack = safety.period
        self.tracking = safety.tracking_limit
        self.window = safety.implausible_window
        self.reference: np.ndarray | None = None
        self.last_q: np.ndarray | None = None
        self.last_t: float | None = None
        self._disagree_since: float | None = None
        self.implausible = 0  # packets rejected here in total
        self.since_accept = 0  # rejected here since the last accepted packet

    def reset(self, fb=None) -> None:
        """Forget the history; with ``fb``: it becomes the last accepted packet."""
        self.last_q = None if fb is None else np.array(fb.q, dtype=np.float64)
        self.last_t = None if fb is None else float(fb.received)
        self._disagree_since = None
        self.since_accept = 0

    def check(self, fb) -> tuple[str, str] | None:
        q = fb.q
        if self.last_q is not None:
            dt = max(0.0, float(fb.received) - self.last_t)
            allowed = self.speed * (dt + self.slack) + self.margin
            jump = np.abs(q - self.last_q)
            if not (jump <= allowed).all():  # also rejects NaN
                i = int(np.argmax(np.where(np.isfinite(jump), jump - allowed, np.inf)))
                return ("implausible_motion",
                        f"joint {i} moved {jump[i]:.4f} rad in {1e3 * dt:.1f} ms since the last accepted packet "
                        f"(physically at most {allowed[i]:.4f} rad)")
        if self.tracking is not None and self.reference is not None and self._disagree_since is not None:
            err = np.abs(q - self.reference)
            if not (err <= self.tracking + self.margin).all() and fb.received - self._disagree_since > self.window:
                i = int(np.argmax(np.where(np.isfinite(err), err - self.tracking, np.inf)))
                return ("implausible_tracking",
                        f"joint {i} is {err[i]:.4f} rad from the streamed reference (tracking limit "
                        f"{self.tracking[i]:.4f} rad) for {1e3 * (fb.received - self._disagree_since):.0f} ms "
                        f"(a position-controlled arm follows its reference within {1e3 * self.window:.0f} ms)")
        return None

    def commit(self, fb) -> None:
        self.last_q = np.array(fb.q, dtype=np.float64)
        self.last_t = float(fb.received)
        self.since_accept = 0
        if self.tracking is not None and self.reference is not None:
            if (np.abs(fb.q - self.reference) <= self.tracking + self.margin).all():
                self._disagree_since = None
            elif self._disagree_since is None:
                self._disagree_since = float(fb.received)

    def reject(self) -> None:
        self.implausible += 1
        self.since_accept += 1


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

    def limit(self, q_new, clamped=None) -> tuple[np.ndarray, np.ndarray]:
        """(q_sent, changed): q_sent obeys both limits (joints in the boolean mask
        ``clamped``: the speed limit only); changed[i] where joint i was cut by more than
        1e-12 rad (rounding of a saturated virtual model is not a cut)."""
        q_new = np.asarray(q_new, dtype=np.float64)
        if not np.isfinite(q_new).all():
            raise NonFiniteOutputError("reference: non-finite joint reference; refusing to stream it")
        if self.q is None:
            raise RuntimeError("ReferenceLimiter.limit: call reset(q) first")
        d = q_new - self.q
        lo = np.maximum(np.minimum(self.d, 0.0) - self.growth, -self.step_max)
        hi = np.minimum(np.maximum(self.d, 0.0) + self.growth, self.step_max)
        if clamped is not None:
            lo = np.where(clamped, -self.step_max, lo)
            hi = np.where(clamped, self.step_max, hi)
        dl = np.minimum(np.maximum(d, lo), hi)
        changed = np.abs(dl - d) > 1e-12
        self.q = self.q + dl
        self.d = dl
        return self.q.copy(), changed
