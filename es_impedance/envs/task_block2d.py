"""The block2d task's registry entry: 2-D block insertion (:mod:`es_impedance.envs.block2d`).

Policy: ESPolicy(2, icnn (16, 16), damping (8, 8)) -> 559 parameters. Initial CEM std 0.25
(the authors' final code; the paper says 0.2: measured over seeds 0-9 with our scene, 0.25
gave 10/10 inserted final policies, 0.2 gave 7/10).

Robust training (``es-impedance train`` without ``--paper``): K = 5 starts per sample and
iteration with sigma = 0.05 m per axis (``start_noise``), CEM std floor 0.02 (the
per-iteration starts make the elite selection noisy and the std collapses by iteration ~35
without it, measured on the block). The CEM mean keeps moving under the floor (its success
on its own 5 starts swings between 0 and 5 until the last iteration), so training also
scores every iteration's mean on 20 validation starts and delivers the best one
(``validated.safetensors``): measured over seeds 0-4 it inserts from 18, 20, 18, 20, 20 of
the 20 fresh starts of experiments/RESULTS.md (the final mean 16, 20, 20, 18, 20).

This module holds strings and small functions only: importing it loads no MuJoCo.
"""

from __future__ import annotations

from .registration import TaskOption, TaskSpec, register_task

__all__ = ["HORIZON", "SPEC", "block_plot_plane"]

#: T, policy steps per episode: the config's default horizon and the registered max_episode_steps
HORIZON = 200


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _with_start(task_kwargs: dict, text: str) -> dict:
    """--start: a name, a comma list of names, or "x,y" in m."""
    parts = [p.strip() for p in text.split(",")]
    start = [float(p) for p in parts] if len(parts) == 2 and all(_is_number(p) for p in parts) else text
    return {**task_kwargs, "start": start}


def block_plot_plane(env) -> dict:
    """The x-y plane of the block centre with the slot walls (:mod:`es_impedance.learn.plots`)."""
    import numpy as np

    from .block_scene import BLOCK_WALLS

    rects = [((cx - sx, cy - sy), 2 * sx, 2 * sy) for (cx, cy), (sx, sy) in BLOCK_WALLS.values()]
    return {"axes": (0, 1), "labels": ("x [m]", "y [m]"), "extent": ((-0.05, 1.05), (-0.95, 0.45)),
            "goal": np.asarray(env.goal, dtype=float), "rects": rects}


SPEC = register_task(TaskSpec(
    name="block2d",
    gym_id="es_impedance/Block2DInsertion-v0",
    env="es_impedance.envs.block2d:Block2DInsertion",
    config="es_impedance.envs.block_scene:Block2DConfig",
    policy_kwargs={"dim": 2, "icnn_hidden": [16, 16], "damping_hidden": [8, 8]},
    default_init_std=0.25,
    noise_field="start_noise", noise_unit="m", noise_per="per axis",
    count_starts=lambda config: len(config.start_set),
    robust_starts=5, robust_noise=0.05, robust_min_std=0.02, robust_validation=20,
    options=(
        TaskOption("--start", "start(s): a name (default, upper_left, right), a comma list of names, or X,Y in m",
                   apply=_with_start, refusal="has named starts; use --start-noise for peg"),
        TaskOption("--reward-distance", "the distance in the reward's position term; geodesic = the shortest path "
                   "around the walls (default: euclidean, the paper's)", choices=("euclidean", "geodesic"),
                   apply=lambda kw, value: {**kw, "reward_distance": value}, refusal="has walls to go around",
                   paper=("euclidean",), paper_reason="the paper's reward uses the euclidean distance"),
    ),
    plot_plane=block_plot_plane,
    horizon=HORIZON,
    ppo_hidden=(16, 16),
))
