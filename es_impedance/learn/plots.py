"""Figures of a learned policy on its task: the shaped potential V_d on the task's plane with
the obstacles and closed-loop paths (the demo's figure, for any task), and a learning curve.

Each task's :class:`~es_impedance.envs.registration.TaskSpec` says what to draw
(``plot_plane``):

* block2d: the x-y plane of the block centre; the slot walls.
* peg: the vertical x-z plane through the goal (y = goal y) of the control point (the peg
  tip by default); the cross-section of the hole's walls and floor.

``V_d`` is evaluated at the error x = p - p* with the out-of-plane error 0, shown as
log10(V_d + 1e-4) (J). Paths are world positions (m) of the controlled point, white when the
episode succeeded (the task's default criterion), red otherwise.

    fig = plot_evaluation(policy, env, "block2d", paths, ok, rows=read_log(run), title="...")
    fig.savefig("eval.png")
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["draw_potential", "draw_learning_curve", "plot_evaluation", "task_plane", "PLOT_SUFFIXES"]

PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def task_plane(env, task: str) -> dict:
    """What to draw for a task (its spec's ``plot_plane``): plotted axes, their labels, world
    extent (m), the goal (world) and obstacle rectangles ((x0, y0), width, height) in the
    plane (m)."""
    from ..envs.registration import load, task_specs

    planes = {s.name: s.plot_plane for s in task_specs() if s.plot_plane is not None}
    if task not in planes:
        raise InvalidInputError(f"task: expected one of {', '.join(map(repr, planes))} (the tasks with a plot "
                                f"plane), got {task!r}")
    return load(planes[task])(env)


def draw_potential(ax, policy, env, task: str, paths=(), ok=(), title: str = "", starts=None) -> None:
    """V_d on the task plane, obstacles, paths ((T + 1, dim) world positions each) coloured by
    success, their starts as dots and the goal as a star."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    plane = task_plane(env, task)
    i, j = plane["axes"]
    (x0, x1), (y0, y1) = plane["extent"]
    goal = plane["goal"]
    X, Y = np.meshgrid(np.linspace(x0, x1, 151), np.linspace(y0, y1, 151))
    E = np.zeros(X.shape + (policy.dim,))
    E[..., i], E[..., j] = X - goal[i], Y - goal[j]
    V = policy.potential(E)
    cs = ax.contourf(X, Y, np.log10(np.maximum(V, 0.0) + 1e-4), levels=30, cmap="viridis")
    plt.colorbar(cs, ax=ax, label="log10(V_d + 1e-4) [J]")
    for (rx, ry), w, h in plane["rects"]:
        ax.add_patch(Rectangle((rx, ry), w, h, color="0.85", ec="k"))
    for path, success in zip(paths, ok):
        path = np.asarray(path)
        ax.plot(path[:, i], path[:, j], color="w" if success else "tab:red", lw=1.6)
        ax.plot(path[0, i], path[0, j], "o", color="w", ms=4)
    ax.plot(goal[i], goal[j], "r*", ms=12)
    ax.set(xlabel=plane["labels"][0], ylabel=plane["labels"][1], title=title, aspect="equal",
           xlim=(x0, x1), ylim=(y0, y1))


def draw_learning_curve(ax, rows) -> None:
    """Return of the CEM mean and of the best sample per iteration; sample success rate, and
    the CEM mean's success on the validation starts where the run validated it."""
    it = [r["iteration"] + 1 for r in rows]
    ax.plot(it, [r["mean_policy_return"] for r in rows], label="return of the CEM mean")
    ax.plot(it, [r["max_return"] for r in rows], alpha=0.6, label="best sample")
    ax.set(xlabel="CEM iteration", ylabel="episode return", title="Learning curve")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(it, [r["success_rate"] for r in rows], "g--", alpha=0.7, label="sample success rate")
    validated = [(k, r["validation_success_rate"]) for k, r in zip(it, rows)
                 if r.get("validation_success_rate") is not None]
    if validated:
        ax2.plot(*zip(*validated), ".", color="tab:purple", ms=3, alpha=0.8, label="CEM mean: validation success")
    ax2.set(ylabel="success rate", ylim=(-0.05, 1.05))
    ax.legend(loc="lower right", fontsize=8)
    ax2.legend(loc="center right", fontsize=8)


def plot_evaluation(policy, env, task: str, paths, ok, rows=None, title: str = ""):
    """A figure: the potential panel (and the learning curve when ``rows`` are given)."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo") and not _has_display():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 2 if rows else 1
    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 5.2), squeeze=False)
    draw_potential(axes[0, 0], policy, env, task, paths, ok, title)
    if rows:
        draw_learning_curve(axes[0, 1], rows)
    fig.tight_layout()
    return fig


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
