"""Goal trajectories for the moving-goal controller: a CSV of t, x, y, z (s, m, base frame).

    t,x,y,z
    0.0,0.38,-0.20,0.25
    2.0,0.38,-0.15,0.25

:class:`GoalTrajectory` interpolates the positions linearly in t and holds the last one
after the end (and the first before t_0 = first t). Stream it into a controller with a tank
(``ctrl.set_goal(traj.position(t))`` at every control step, then ``ctrl.update``): the goal
the law uses follows it no faster than the speed limit and only as far as the tank pays
(:mod:`es_impedance.control.tank`). Used by ``es-impedance yumi --trajectory goals.csv``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["GoalTrajectory", "TrackingError"]

COLUMNS = ("t", "x", "y", "z")


@dataclass(frozen=True)
class GoalTrajectory:
    """Times t (n,) in s, strictly increasing, and positions (n, 3) in m."""

    times: np.ndarray
    positions: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64)
        p = np.asarray(self.positions, dtype=np.float64)
        if t.ndim != 1 or t.size < 1 or p.shape != (t.size, 3):
            raise InvalidInputError(f"trajectory: expected times (n,) and positions (n, 3), got {t.shape} and {p.shape}")
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            bad = int(np.flatnonzero(~(np.isfinite(t) & np.isfinite(p).all(axis=1)))[0])
            raise InvalidInputError(f"trajectory: row {bad} is not finite (t = {t[bad]!r}, position = {p[bad].tolist()})")
        if np.any(np.diff(t) <= 0):
            bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise InvalidInputError(f"trajectory: times must increase strictly; row {bad} has t = {t[bad]} s after "
                                    f"t = {t[bad - 1]} s")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    @classmethod
    def from_csv(cls, path) -> "GoalTrajectory":
        """Read a CSV with the header ``t,x,y,z`` (any column order; extra columns ignored)
        or four unnamed numeric columns in that order."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise InvalidInputError(f"trajectory: cannot read {str(path)!r}: {exc}") from None
        rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
        if not rows:
            raise InvalidInputError(f"trajectory: {str(path)!r} has no rows")
        head = [c.strip().lower() for c in rows[0]]
        first = 1
        if all(c in head for c in COLUMNS):
            idx = [head.index(c) for c in COLUMNS]
            rows, first = rows[1:], 2
        else:
            idx = [0, 1, 2, 3]
        data = []
        for i, r in enumerate(rows, start=first):
            try:
                data.append([float(r[j]) for j in idx])
            except (IndexError, ValueError):
                raise InvalidInputError(f"trajectory: {str(path)!r} line {i}: expected numbers in columns t, x, y, z "
                                        f"(s, m), got {r!r}") from None
        if not data:
            raise InvalidInputError(f"trajectory: {str(path)!r} has a header but no data rows")
        a = np.asarray(data, dtype=np.float64)
        return cls(a[:, 0], a[:, 1:])

    def to_csv(self, path) -> None:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for t, p in zip(self.times, self.positions):
                w.writerow([repr(float(t))] + [repr(float(v)) for v in p])

    @property
    def duration(self) -> float:
        """Last minus first time (s)."""
        return float(self.times[-1] - self.times[0])

    @property
    def max_speed(self) -> float:
        """Largest speed between consecutive points (m/s; 0 for one point)."""
        if self.times.size < 2:
            return 0.0
        return float(np.max(np.linalg.norm(np.diff(self.positions, axis=0), axis=1) / np.diff(self.times)))

    def position(self, t: float) -> np.ndarray:
        """Target position (3,) at time t (s), linear between points, held outside."""
        if not math.isfinite(t):
            raise InvalidInputError(f"t: expected a finite time in s, got {t!r}")
        ts = self.times
        if t <= ts[0]:
            return self.positions[0].copy()
        if t >= ts[-1]:
            return self.positions[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        s = (t - ts[i]) / (ts[i + 1] - ts[i])
        return (1.0 - s) * self.positions[i] + s * self.positions[i + 1]



class TrackingError:
    """Running tracking error of a tool against a :class:`GoalTrajectory`, in constant
    memory (a run on the wire may last hours): :meth:`add` one measured tool position p (m)
    at time t (s); :attr:`rms` = sqrt(mean_i |p_i - target(t_i)|^2) (m) and :attr:`max`
    = max_i |p_i - target(t_i)| (m) over the samples added (NaN before the first)."""

    def __init__(self, trajectory: GoalTrajectory) -> None:
        self.trajectory = trajectory
        self.count = 0
        self._sum_sq = 0.0
        self._max = 0.0

    def add(self, t: float, position) -> float:
        """Add the tool position (3,) measured at time t; returns its error |p - target(t)| (m)."""
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InvalidInputError(f"position: expected a finite tool position (3,) in m, got {p.tolist()!r}")
        e = float(np.linalg.norm(p - self.trajectory.position(t)))
        self.count += 1
        self._sum_sq += e * e
        self._max = max(self._max, e)
        return e

    @property
    def rms(self) -> float:
        return math.sqrt(self._sum_sq / self.count) if self.count else math.nan

    @property
    def max(self) -> float:
        return self._max if self.count else math.nan
