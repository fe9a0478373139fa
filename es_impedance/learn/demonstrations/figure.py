"""The figure of a fit (:func:`plot_fit`): the shaped potential's level sets sqrt(V_d)
(sqrt(J)) in the x-y plane through the goal, the demonstrations, their reproductions and
rollouts from a grid of fresh starts at rest. Lengths are in m times ``unit`` on the axes.

matplotlib is imported when :func:`plot_fit` runs, not when this module is imported.
"""

from __future__ import annotations

import numpy as np

from .checks import count_at_least
from .data import Demonstration
from .fit import FitResult
from .metrics import reproduce, simulate

__all__ = ["plot_fit"]


def plot_fit(fit: FitResult, demos, title: str = "", grid: int = 5, substeps: int = 10, unit: float = 1.0,
             unit_label: str = "m"):
    """A figure of a fit (2-D, or the x-y plane through the goal of a 3-D fit): the shaped
    potential's level sets sqrt(V_d(e)) (the NF policy: its V), the demonstrations (black,
    dashed), the fitted policy rolled out from their first states (red) and from a
    ``grid`` x ``grid`` grid of fresh starts at rest over the demonstrations' extent (white;
    1.5 times the mean demonstration duration). Lengths are multiplied by ``unit`` for the
    axes (1000 and "mm" for LASA). Returns a matplotlib Figure."""
    import matplotlib.pyplot as plt

    if isinstance(demos, Demonstration):
        demos = [demos]
    grid = count_at_least(grid, "grid", 2)
    dim = fit.policy.dim
    goal = np.asarray(fit.goal, dtype=np.float64)
    pts = np.concatenate([d.position[:, :2] for d in demos] + [goal[None, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * max(float((hi - lo).max()), 1e-6)
    lo, hi = lo - pad, hi + pad
    X, Y = np.meshgrid(np.linspace(lo[0], hi[0], 121), np.linspace(lo[1], hi[1], 121))
    E = np.zeros(X.shape + (dim,))
    E[..., 0], E[..., 1] = X - goal[0], Y - goal[1]
    V = np.maximum(fit.policy.potential(E), 0.0)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    cs = ax.contourf(X * unit, Y * unit, np.sqrt(V), levels=25, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="sqrt(V_d) [sqrt(J)]")
    duration = 1.5 * float(np.mean([d.duration for d in demos]))
    gx, gy = np.meshgrid(np.linspace(lo[0] + pad / 2, hi[0] - pad / 2, grid), np.linspace(lo[1] + pad / 2, hi[1] - pad / 2, grid))
    starts = np.zeros((gx.size, dim))
    starts[:, 0], starts[:, 1] = gx.ravel() - goal[0], gy.ravel() - goal[1]
    t = np.linspace(0.0, duration, 150)
    fresh, _ = simulate(fit.policy, starts, np.zeros_like(starts), t, fit.config.mass, substeps,
                        fit.config.plant_damping, fit.config.force_limit)
    for path in fresh:
        ax.plot((path[:, 0] + goal[0]) * unit, (path[:, 1] + goal[1]) * unit, color="w", lw=0.8, alpha=0.8)
        ax.plot((path[0, 0] + goal[0]) * unit, (path[0, 1] + goal[1]) * unit, "o", color="w", ms=2.5)
    pos, _ = reproduce(fit, demos, substeps)
    for i, (d, p) in enumerate(zip(demos, pos)):
        ax.plot(d.position[:, 0] * unit, d.position[:, 1] * unit, "k--", lw=1.4, label="demonstrations" if i == 0 else None)
        ax.plot(p[:, 0] * unit, p[:, 1] * unit, color="tab:red", lw=1.6, label="reproductions" if i == 0 else None)
    ax.plot(goal[0] * unit, goal[1] * unit, "r*", ms=12)
    ax.set(xlabel=f"x [{unit_label}]", ylabel=f"y [{unit_label}]", title=title, aspect="equal",
           xlim=(lo[0] * unit, hi[0] * unit), ylim=(lo[1] * unit, hi[1] * unit))
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig
