"""Continuous limit conditions of the control loop, logged when they begin and when they
end.

A limit that holds for many cycles (the virtual model at its speed, acceleration or joint
limit, the tracking clamp, the rate limit on the streamed reference, a measured limit in
torque mode) is logged once when it begins and, with the number of cycles it lasted, once
when it ends (``limit_cleared``), never once per cycle.
"""

from __future__ import annotations

import numpy as np

from .admittance import StepFlags
from .safety import SafetyLog

__all__ = ["LimitEvents"]

_LIMIT_KINDS = ("speed", "acceleration", "joint", "tracking")
_LIMIT_EVENT = {"speed": "speed_limit", "acceleration": "acceleration_limit", "joint": "joint_limit",
                "tracking": "tracking_limit"}


class LimitEvents:
    """For each limit kind (speed, acceleration, joint, tracking, rate), the number of
    consecutive cycles it has been active (``active``, 0: not active)."""

    def __init__(self) -> None:
        self.active = {k: 0 for k in (*_LIMIT_KINDS, "rate")}

    def virtual(self, log: SafetyLog, t: float, flags: StepFlags, q, v) -> None:
        """The virtual model's limits this cycle (admittance mode); q, v: its state."""
        for k in _LIMIT_KINDS:
            on = getattr(flags, k)
            n = self.active[k]
            if on and n == 0:
                log.record(t, _LIMIT_EVENT[k], f"{k} limit active", q=q, v=v)
            elif not on and n > 0:
                log.record(t, "limit_cleared", f"{k} limit released after {n} cycles", limit=k, cycles=n)
            self.active[k] = n + 1 if on else 0

    def measured(self, log: SafetyLog, t: float, flags: StepFlags, q, qdot) -> None:
        """The measured speed and joint limits this cycle (torque mode: the loop stops)."""
        for k in ("speed", "joint"):
            on, n = getattr(flags, k), self.active[k]
            if on and n == 0:
                log.record(t, _LIMIT_EVENT[k], f"measured {k} beyond its limit (torque mode): stopping",
                           q=q, qdot=qdot)
            self.active[k] = n + 1 if on else 0

    def rate(self, log: SafetyLog, t: float, cut: np.ndarray, q_ref: np.ndarray) -> None:
        """The rate limit on the streamed reference this cycle (cut: the joints it cut)."""
        if cut.any():
            if self.active["rate"] == 0:
                log.record(t, "rate_limit", "reference cut to the speed / acceleration limits against the "
                           "previously streamed reference", joints=np.flatnonzero(cut), q=q_ref)
            self.active["rate"] += 1
        elif self.active["rate"]:
            log.record(t, "limit_cleared", f"rate limit released after {self.active['rate']} cycles",
                       limit="rate", cycles=self.active["rate"])
            self.active["rate"] = 0
