"""The peg task's registry entry: peg-in-hole on the YuMi arm (:mod:`es_impedance.envs.peg`).

Policy: ESPolicy(3, icnn (24, 24), damping (12, 12)) -> 1236 parameters. Initial CEM std 0.2
(the paper). Measured on the peg (seeds 0-2): with the paper's settings 1 of 3 final
policies is inserted (CEM's std collapses by iteration ~30 and the others rest on the
hole's rim, where the learned potential restricted to the rim plane has its minimum); a std
floor ``min_std=0.02`` (``--min-std 0.02``) gave 3 of 3 within 60 iterations, and init std
0.3 inserted seed 0 too.

Robust training (``es-impedance train`` without ``--paper``): K = 4 starts per sample and
iteration with sigma = 0.1 rad per joint (``initial_joint_noise``), CEM std floor 0.05 (K = 3
at sigma 0.05 with floor 0.02 met the generalisation target on 2 of 4 seeds, K = 4 at sigma
0.1 with floor 0.02 stalled outside the hole on seed 3 with its std at the floor by
iteration 20; with floor 0.05 all seeds insert from every start we tried). Training
validates every 5th iteration's mean on 20 starts in each of two holes, ours and the
paper's physical one: the final means meet the generalisation target on our scene but only
2 of 5 in the physical hole, while earlier means of the same runs insert in both (measured
on seed 4: the means of iterations 35, 40 and 50 inserted from 16/16 starts at sigma 0.05 in
both holes, the final one 8/16 in the physical hole). With 20 validation starts per hole
the validated means meet the target in both holes on 5/5 seeds (10 starts: 4/5);
validating every 5th iteration adds 40 episodes per 5 iterations to the 68 of each
iteration (about 12 % more episodes; counted, not timed).

This module holds strings and small functions only: importing it loads no MuJoCo or
Pinocchio.
"""

from __future__ import annotations

from .registration import PhysicsVariants, SceneVariants, TaskOption, TaskSpec, register_task

__all__ = ["HORIZON", "SPEC", "peg_plot_plane"]

#: T, policy steps per episode: the config's default horizon and the registered max_episode_steps
HORIZON = 200


def peg_plot_plane(env) -> dict:
    """The vertical x-z plane through the goal of the control point, with the cross-section
    of the hole's walls and floor (:mod:`es_impedance.learn.plots`)."""
    import numpy as np

    c = env.config
    hx, _, hz = env.hole_position
    a, t, depth = c.hole_half_width, c.wall_thickness, c.hole_depth
    rects = [((hx - a - t, hz - depth), t, depth), ((hx + a, hz - depth), t, depth),
             ((hx - 0.15, hz - depth - 0.02), 0.3, 0.02)]
    goal = np.asarray(env.goal_position, dtype=float)
    start = env.tip_start
    xs = (min(goal[0], start[0]) - 0.1, max(goal[0], start[0]) + 0.1)
    zs = (min(goal[2], start[2]) - 0.04, max(goal[2], start[2]) + 0.06)
    return {"axes": (0, 2), "labels": ("x [m]", "z [m]"), "extent": (xs, zs), "goal": goal, "rects": rects}


SPEC = register_task(TaskSpec(
    name="peg",
    gym_id="es_impedance/PegInHole-v0",
    env="es_impedance.envs.peg:PegInHole",
    config="es_impedance.envs.peg_scene:PegConfig",
    policy_kwargs={"dim": 3, "icnn_hidden": [24, 24], "damping_hidden": [12, 12]},
    default_init_std=0.2,
    noise_field="initial_joint_noise", noise_unit="rad", noise_per="per joint",
    robust_starts=4, robust_noise=0.1, robust_min_std=0.05, robust_validation=20, robust_validation_every=5,
    robust_validation_scenes=("sim", "physical"),
    options=(
        TaskOption("--joint-noise", "the same as --start-noise (rad per joint)", type=float, alias="--start-noise",
                   refusal="has initial joint noise (use --start-noise)"),
        TaskOption("--robot", "the arm (default yumi_right; yumi_left, panda, panda_hand); the hole goes under its "
                   "tool at home", apply=lambda kw, value: {**kw, "robot": value}, refusal="runs on an arm"),
    ),
    scenes=SceneVariants(
        "hole", ("sim", "physical"), "es_impedance.envs.peg_scene:hole_scene",
        help="sim = the authors' scene (square, 2 mm clearance, frictionless; default), physical = the paper's "
             "physical hole (round, 1 mm clearance, friction 0.3)",
        validation_help="the holes to validate in (default: sim physical, our square hole and the paper's "
                        "physical one)",
        refusal="has a hole"),
    physics=PhysicsVariants(
        ("reference", "fast"), "es_impedance.envs.peg_scene:physics_scene",
        help="the physics of the training rollouts: reference = RK4 at 10 ms x 5 steps per policy step (default); "
             "fast = implicitfast at 10 ms x 5 (one collision pass per step), chosen by measurement "
             "(experiments/peg_physics.py); validation and the final evaluation always run in the reference "
             "physics"),
    plot_plane=peg_plot_plane,
    horizon=HORIZON,
    ppo_hidden=(32, 32),
    action_bound_option="action_bound",
))
