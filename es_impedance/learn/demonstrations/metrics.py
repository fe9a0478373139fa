"""Reproductions of a fit and their metrics against the demonstrations.

* :func:`simulate`: numpy rollout of m xddot = u(x, xdot) - b xdot (the goal at 0) with the
  integrator of :mod:`.torch_models` (per sample interval ``substeps`` semi-implicit Euler
  steps, the damping implicit; explicit and clipped with a force limit); any policy with
  ``potential_grad`` and ``damping`` (or ``damping_at``, the NF policy). Units: m, m/s, kg,
  N s/m, N.
* :func:`reproduce`: the fitted policy rolled out from each demonstration's first state at
  its time stamps, in world coordinates (m).
* Metrics, in the units of the arrays given (the LASA benchmark reports mm): the swept
  error area (Khansari-Zadeh & Billard 2014, eq. 14, 2-D: the sum over consecutive steps of
  the quadrilateral x_k, x_{k+1}, x_hat_{k+1}, x_hat_k as the two triangles
  (x_k, x_{k+1}, x_hat_{k+1}) and (x_k, x_hat_{k+1}, x_hat_k)), the time-aligned velocity
  RMSE, the DTW distance (the mean Euclidean distance along the optimal dynamic-time-warping
  alignment) and the final distance to the goal (:func:`reproduction_metrics`).

Bad input raises InvalidInputError naming the argument.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ...exceptions import InvalidInputError
from .checks import checked_array, count_at_least, positive_number, time_stamps
from .data import Demonstration
from .fit import FitResult

__all__ = ["simulate", "reproduce", "swept_error_area", "dtw_distance", "ReproductionMetrics",
           "reproduction_metrics"]


def _damping_at(policy, x, v):
    at = getattr(policy, "damping_at", None)  # the NF policy's damping depends on the position
    return at(x) if callable(at) else policy.damping(v)


def simulate(policy, x0, v0, t, mass: float = 1.0, substeps: int = 10, plant_damping: float = 0.0,
             force_limit: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Roll m xddot = u(x, xdot) - b xdot out (b = ``plant_damping``; u clipped per axis to
    +-``force_limit`` when given) from errors x0 (B, dim) m and velocities v0 (B, dim) m/s at
    the times t (n,) s (t[0] is the start) with the integrator of the package docstring
    (``substeps`` steps per interval). Returns positions and velocities (B, n, dim); the
    policy acts on errors (goal at 0). numpy; any policy with potential_grad and damping
    (or damping_at, the NF policy)."""
    t = time_stamps(t)
    mass = positive_number(mass, "mass", "kg")
    substeps = count_at_least(substeps, "substeps", 1)
    ok = isinstance(plant_damping, (int, float)) and not isinstance(plant_damping, bool)
    if not ok or not math.isfinite(plant_damping) or plant_damping < 0:
        raise InvalidInputError(f"plant_damping: expected a finite number >= 0 (N s/m), got {plant_damping!r}")
    if force_limit is not None:
        force_limit = positive_number(force_limit, "force_limit", "N")
    x = checked_array(x0, "x0")
    v = checked_array(v0, "v0")
    if x.ndim == 1:
        x, v = x[None], v.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != policy.dim or v.shape != x.shape:
        raise InvalidInputError(f"x0, v0: expected shape (B, {policy.dim}) each, got {x.shape} and {v.shape}")
    B, dim = x.shape
    xs = np.empty((B, t.shape[0], dim))
    vs = np.empty_like(xs)
    xs[:, 0], vs[:, 0] = x, v
    eye = np.eye(dim)
    for k in range(t.shape[0] - 1):
        h = (t[k + 1] - t[k]) / substeps
        for _ in range(substeps):
            f = -policy.potential_grad(x)
            D = _damping_at(policy, x, v)
            if force_limit is None:
                v = np.linalg.solve(mass * eye + h * (D + plant_damping * eye), (mass * v + h * f)[..., None])[..., 0]
            else:
                u = np.clip(f - np.einsum("bij,bj->bi", D, v), -force_limit, force_limit)
                v = (mass * v + h * u) / (mass + h * plant_damping)
            x = x + h * v
        xs[:, k + 1], vs[:, k + 1] = x, v
    return xs, vs


def reproduce(fit: FitResult, demos, substeps: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (m, m/s; world coordinates, the goal added back) of the fitted
    policy rolled out from each demonstration's first state at its time stamps: lists of
    (n_d, dim) arrays."""
    if isinstance(demos, Demonstration):
        demos = [demos]
    pos, vel = [], []
    for d in demos:
        xs, vs = simulate(fit.policy, d.position[:1] - fit.goal, d.velocity[:1], d.t, fit.config.mass, substeps,
                          fit.config.plant_damping, fit.config.force_limit)
        pos.append(xs[0] + fit.goal)
        vel.append(vs[0])
    return pos, vel


def _triangle_area(a, b, c):
    u, w = b - a, c - a
    return 0.5 * np.abs(u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0])


def swept_error_area(reference, reproduction) -> float:
    """Swept error area between two time-aligned 2-D paths (n, 2) (Khansari-Zadeh & Billard
    2014, eq. 14): the sum over k of the area of the quadrilateral
    (r_k, r_{k+1}, q_{k+1}, q_k), as the sum of its triangles (r_k, r_{k+1}, q_{k+1}) and
    (r_k, q_{k+1}, q_k). Units: the square of the inputs'."""
    r = checked_array(reference, "reference")
    q = checked_array(reproduction, "reproduction")
    if r.ndim != 2 or r.shape[1] != 2 or q.shape != r.shape:
        raise InvalidInputError(f"reference, reproduction: expected two (n, 2) paths of equal length, "
                                f"got {r.shape} and {q.shape}")
    a = _triangle_area(r[:-1], r[1:], q[1:]) + _triangle_area(r[:-1], q[1:], q[:-1])
    return float(a.sum())


def dtw_distance(reference, reproduction) -> float:
    """Dynamic time warping: the mean Euclidean distance along the optimal alignment of two
    sampled paths (n, dim) and (k, dim) (monotone, steps (1,0), (0,1), (1,1); the path cost is
    the sum of the aligned pairs' distances, divided by the number of pairs on that path).
    Units: the inputs'."""
    r = checked_array(reference, "reference")
    q = checked_array(reproduction, "reproduction")
    if r.ndim != 2 or q.ndim != 2 or r.shape[1] != q.shape[1]:
        raise InvalidInputError(f"reference, reproduction: expected (n, dim) and (k, dim) paths, got {r.shape} and {q.shape}")
    cost = np.linalg.norm(r[:, None] - q[None], axis=-1)
    n, k = cost.shape
    acc = np.full((n + 1, k + 1), np.inf)
    length = np.zeros((n + 1, k + 1))
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, k + 1):
            choices = (acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])
            c = int(np.argmin(choices))
            prev = ((i - 1, j - 1), (i - 1, j), (i, j - 1))[c]
            acc[i, j] = cost[i - 1, j - 1] + choices[c]
            length[i, j] = length[prev] + 1
    return float(acc[n, k] / length[n, k])


@dataclass(frozen=True)
class ReproductionMetrics:
    """Metrics of reproductions against demonstrations, averaged over the demonstrations (in
    the units of the arrays given: the LASA benchmark converts to mm): sea (area; 2-D only,
    else None), velocity_rmse, dtw, final_distance (of the reproduction's last point to the
    goal)."""

    sea: float | None
    velocity_rmse: float
    dtw: float
    final_distance: float
    n: int

    def to_dict(self) -> dict:
        return asdict(self)


def reproduction_metrics(demos, positions, velocities, goal, scale: float = 1.0) -> ReproductionMetrics:
    """:class:`ReproductionMetrics` of reproductions (lists of (n_d, dim) world positions and
    velocities, time-aligned with the demonstrations) against ``demos``; every length is
    multiplied by ``scale`` first (1000: m -> mm)."""
    if isinstance(demos, Demonstration):
        demos = [demos]
    if len(positions) != len(demos) or len(velocities) != len(demos):
        raise InvalidInputError(f"positions, velocities: expected {len(demos)} reproductions each, "
                                f"got {len(positions)} and {len(velocities)}")
    scale = positive_number(scale, "scale", "length unit per m")
    goal = np.asarray(goal, dtype=np.float64)
    sea, vr, dtw, fin = [], [], [], []
    for d, p, v in zip(demos, positions, velocities):
        p, v = np.asarray(p) * scale, np.asarray(v) * scale
        ref, refv = d.position * scale, d.velocity * scale
        if p.shape != ref.shape or v.shape != ref.shape:
            raise InvalidInputError(f"positions, velocities: expected {ref.shape} per reproduction (the "
                                    f"demonstration's), got {p.shape} and {v.shape}")
        if d.dim == 2:
            sea.append(swept_error_area(ref, p))
        vr.append(float(np.sqrt(np.mean(np.sum((v - refv) ** 2, axis=-1)))))
        dtw.append(dtw_distance(ref, p))
        fin.append(float(np.linalg.norm(p[-1] - goal * scale)))
    return ReproductionMetrics(float(np.mean(sea)) if sea else None, float(np.mean(vr)), float(np.mean(dtw)),
                               float(np.mean(fin)), len(demos))
