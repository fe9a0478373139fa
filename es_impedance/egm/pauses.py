"""How often this machine stops running a process: a check of the control PC.

A 250 Hz EGM loop must answer every feedback packet within 4 ms. However short the
controller's cycle is, it misses that deadline whenever the process is not running for
longer than that: preempted by another process, throttled, or (on a virtual machine) the
whole VM paused by its hypervisor. :func:`measure_pauses` measures this floor directly:
it spins on the monotonic clock for ``seconds`` (optionally on each CPU at once, in child
processes) and records every gap between consecutive readings longer than
``threshold``. Nothing else runs in the loop, so every gap is time the process was not
running, not code.

    report = measure_pauses(10.0)
    print(report.summary())
    report.expected_miss_fraction(compute=150e-6)   # ~ rate(> 4 ms) x compute

The expected fraction of missed deadlines for a cycle whose compute (from the packet
being readable to the answer being sent) lasts ``c`` is about ``rate * c`` with rate the
number of pauses longer than the period per second: a pause that starts inside the
compute window delays the answer past the deadline; one that starts while the loop
waits does not count against it (the packet is then read after the pause). A dedicated
control PC (no hypervisor, isolated core, PREEMPT_RT kernel) should show no pause
longer than 4 ms at all; the EGM section of the README has the checklist.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .._validation import positive_float
from ..exceptions import InvalidInputError

__all__ = ["PauseReport", "measure_pauses"]


@dataclass(frozen=True)
class PauseReport:
    """Gaps (s) longer than ``threshold`` seen by a spinning clock reader.

    seconds: length of the measurement (s); cpu: the CPU it was pinned to (None: not
    pinned); starts: monotonic time of the last reading before each gap (s); gaps: gap
    lengths (s), same order.
    """

    seconds: float
    threshold: float
    cpu: int | None
    starts: np.ndarray = field(repr=False)
    gaps: np.ndarray = field(repr=False)

    def count(self, longer_than: float) -> int:
        return int(np.count_nonzero(self.gaps > longer_than))

    def rate(self, longer_than: float) -> float:
        """Pauses longer than ``longer_than`` (s) per second."""
        return self.count(longer_than) / self.seconds

    @property
    def longest(self) -> float:
        return float(self.gaps.max()) if self.gaps.size else 0.0

    @property
    def paused_fraction(self) -> float:
        """Fraction of the time spent in gaps longer than the threshold."""
        return float(self.gaps.sum()) / self.seconds

    def expected_miss_fraction(self, compute: float, period: float = 0.004) -> float:
        """About rate(> period - compute) x compute: the fraction of cycles of that
        compute time (s) that a pause would push past the period."""
        compute = positive_float(compute, "compute", unit="s")
        return min(1.0, self.rate(max(period - compute, 0.0)) * compute)

    def overlapping(self, other: "PauseReport") -> int:
        """How many of these gaps overlap a gap of ``other`` (measured at the same time on
        another CPU): pauses of the whole machine, not of one process."""
        ends = other.starts + other.gaps
        return int(sum(bool(np.any((other.starts < s + g) & (ends > s))) for s, g in zip(self.starts, self.gaps)))

    def summary(self, period: float = 0.004) -> str:
        where = "" if self.cpu is None else f" on CPU {self.cpu}"
        return (f"{self.seconds:.0f} s of spinning{where}: {self.count(1e-3)} pauses > 1 ms, "
                f"{self.count(period)} > {1e3 * period:g} ms ({self.rate(period):.2f}/s), longest "
                f"{1e3 * self.longest:.1f} ms, {100 * self.paused_fraction:.2f} % of the time paused")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["starts"], d["gaps"] = self.starts.tolist(), self.gaps.tolist()
        return d


def _spin(seconds: float, threshold: float, cpu: int | None) -> tuple[list, list]:
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    clock = time.monotonic
    t0 = last = clock()
    end = t0 + seconds
    starts, gaps = [], []
    while True:
        t = clock()
        if t - last > threshold:
            starts.append(last)
            gaps.append(t - last)
        last = t
        if t >= end:
            return starts, gaps


def _spin_child(args, conn) -> None:
    conn.send(json.dumps(_spin(*args)))
    conn.close()


def measure_pauses(seconds: float = 10.0, threshold: float = 5e-4, cpus=None) -> PauseReport | list[PauseReport]:
    """Spin on the monotonic clock for ``seconds`` and report every gap longer than
    ``threshold`` (s).

    cpus: None measures in this process, unpinned (one :class:`PauseReport`); a list of
    CPU indices (or "all") measures on each of them at the same time, one child process
    pinned to each (a list of reports; compare them with :meth:`PauseReport.overlapping`
    to tell machine-wide pauses from per-CPU ones). Linux only for pinning."""
    seconds = positive_float(seconds, "seconds", unit="s")
    threshold = positive_float(threshold, "threshold", unit="s")
    if cpus is None:
        starts, gaps = _spin(seconds, threshold, None)
        return PauseReport(seconds, threshold, None, np.asarray(starts), np.asarray(gaps))
    if not hasattr(os, "sched_getaffinity"):
        raise OSError("cpus: pinning to CPUs needs Linux (os.sched_setaffinity)")
    allowed = sorted(os.sched_getaffinity(0))
    cpus = allowed if cpus == "all" else list(cpus)
    bad = [c for c in cpus if c not in allowed]
    if bad or not cpus:
        raise InvalidInputError(f"cpus: expected CPUs from {allowed} (or 'all'), got {cpus!r}")
    ctx = mp.get_context("spawn")
    jobs = []
    for c in cpus:
        parent, child = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_spin_child, args=((seconds, threshold, c), child), daemon=True)
        p.start()
        jobs.append((c, p, parent))
    reports = []
    for c, p, conn in jobs:
        starts, gaps = json.loads(conn.recv())
        p.join()
        reports.append(PauseReport(seconds, threshold, c, np.asarray(starts), np.asarray(gaps)))
    return reports


def main(argv=None) -> int:
    """``python -m es_impedance.egm.pauses [--seconds 30] [--all-cpus]``: print the pause
    floor of this machine; exit 1 when any pause exceeded ``--period`` (a 4 ms EGM
    deadline would have been missed), else 0."""
    import argparse

    ap = argparse.ArgumentParser(allow_abbrev=False, prog="python -m es_impedance.egm.pauses", description=main.__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--period", type=float, default=0.004, help="the deadline to check against (s)")
    ap.add_argument("--all-cpus", action="store_true", help="measure on every CPU at once (pinned children)")
    args = ap.parse_args(argv)
    out = measure_pauses(args.seconds, cpus="all" if args.all_cpus else None)
    reports = out if isinstance(out, list) else [out]
    for r in reports:
        print(r.summary(args.period))
    if len(reports) > 1:
        print(f"gaps on CPU {reports[0].cpu} overlapping one on CPU {reports[1].cpu}: "
              f"{reports[0].overlapping(reports[1])} of {reports[0].count(0.0)} (machine-wide pauses)")
    worst = max(r.longest for r in reports)
    ok = worst <= args.period
    print(f"longest pause {1e3 * worst:.2f} ms: {'every' if ok else 'NOT every'} {1e3 * args.period:g} ms deadline "
          f"could have been met by a loop on this machine")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
