"""Timing of the control loop: real-time scheduling of its process and the per-cycle
compute and latency statistics that a run reports (``RunResult.stats``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

__all__ = ["try_realtime", "CycleStats"]


def try_realtime(priority: int = 80, pid: int = 0) -> str | None:
    """Give process ``pid`` (0: this one) the SCHED_FIFO real-time policy at ``priority``.
    Returns None on success or the reason it was not possible (needs privileges, Linux)."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


@dataclass
class CycleStats:
    """Per-cycle compute times (s): from the feedback packet being readable to the
    command being sent (receive + parse, model update, policy, integration, send)."""

    compute: list = field(default_factory=list)
    receive: list = field(default_factory=list)  # the receive + parse part of compute
    # kernel arrival stamp -> command sent (s): compute plus the time the process took to
    # notice the packet (wake-up, or a pause of the machine); transports with stamps only
    latency: list = field(default_factory=list)
    skipped: int = 0  # feedback packets superseded unread (two or more waiting at once)

    def summary(self, period: float) -> dict:
        c = np.asarray(self.compute, dtype=np.float64)
        if c.size == 0:
            return {"cycles": 0}
        missed = int(np.count_nonzero(c > period))
        r = np.asarray(self.receive, dtype=np.float64)
        lat = np.asarray(self.latency, dtype=np.float64)
        latency = {}
        if lat.size:
            latency = {"latency_median": float(np.median(lat)), "latency_p99": float(np.percentile(lat, 99)),
                       "latency_over_period": int(np.count_nonzero(lat > period))}
        return {
            "cycles": int(c.size),
            "mean": float(c.mean()),
            "median": float(np.median(c)),
            "p99": float(np.percentile(c, 99)),
            "receive_median": float(np.median(r)) if r.size else None,
            "receive_p99": float(np.percentile(r, 99)) if r.size else None,
            "max": float(c.max()),
            "over_period": missed,
            "missed_fraction": missed / c.size,  # compute longer than the period
            "skipped_packets": int(self.skipped),
            "skipped_fraction": int(self.skipped) / (c.size + int(self.skipped)),
            **latency,
        }

