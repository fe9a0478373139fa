"""The block task's episodes in lockstep: the rollout driver's hooks of
:class:`~es_impedance.envs.block2d.Block2DInsertion` (:meth:`~es_impedance.envs.task.Task.episode_batch`).

E MjData advance with the forces U (E, 2) applied as the actuators' controls; the loop stores
the states and forces, and the rewards and criteria are computed from them at the end
(elementwise, per member: a member's numbers do not depend on the batch), so a step holds
only the physics.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ..exceptions import NonFiniteOutputError
from .rollout import RolloutResult, Trajectories
from .stability import check_start_clear, check_warnings

if TYPE_CHECKING:
    from .block2d import Block2DInsertion

__all__ = ["BlockBatch", "squared_norm2"]


class BlockBatch:
    """E episodes of the block task in lockstep (module docstring)."""

    def __init__(self, env: "Block2DInsertion", datas, starts: np.ndarray) -> None:
        self.env, self.datas = env, datas
        E, T = starts.shape[0], env.horizon
        for d, p in zip(datas, starts):
            env.reset_data(d, p, np.zeros(2))
            check_start_clear(env.model, d, "start")
        self.qpos = [d.qpos for d in datas]
        self.qvel = [d.qvel for d in datas]
        self.ctrl = [d.ctrl for d in datas]
        # (T + 1, E, 2) states and (T, E, 2) forces
        self.Xs = np.empty((T + 1, E, 2))
        self.Vs = np.empty((T + 1, E, 2))
        self.Us = np.empty((T, E, 2))
        self.Xs[0] = starts - env.goal
        self.Vs[0] = 0.0
        self.t = 0

    def observe(self):
        return self.Xs[self.t], self.Vs[self.t]

    def step(self, U) -> None:
        env, t = self.env, self.t
        m, fs, step = env.model, env.config.frame_skip, mujoco.mj_step
        self.Us[t] = U
        X, V = self.Xs[t + 1], self.Vs[t + 1]
        qpos, qvel, ctrl, datas = self.qpos, self.qvel, self.ctrl, self.datas
        for p in range(len(datas)):
            ctrl[p][:] = U[p]
            step(m, datas[p], fs)
            X[p] = qpos[p]
            V[p] = qvel[p]
        X -= env.goal
        self.t = t + 1

    def finish(self, record: bool) -> RolloutResult:
        for p, d in enumerate(self.datas):
            check_warnings(d, f"rollout_population member {p}")
        env, Xs, Vs, Us = self.env, self.Xs, self.Vs, self.Us
        T, cfg = env.horizon, env.config
        if not (np.isfinite(Xs).all() and np.isfinite(Vs).all()):
            raise NonFiniteOutputError("rollout: the simulation produced a non-finite state")
        # elementwise squares (not einsum): each member's numbers do not depend on the batch
        e2 = squared_norm2(Xs[1:])
        final = np.zeros((T, 1), dtype=bool)
        final[-1] = True
        d2 = env.reward_distance2(Xs[1:], e2)
        rewards = env.reward_fn.step_reward(d2, squared_norm2(Vs[1:]), squared_norm2(Us), final)
        depth = env.insertion_depth(Xs + env.goal)
        min_d = np.sqrt(np.minimum(e2.min(axis=0), squared_norm2(Xs[0])))
        max_depth = depth.max(axis=0)
        s_depth = max_depth >= cfg.success_depth
        s_dist = min_d < cfg.success_distance
        X = Xs[-1]
        tr = None
        if record:
            obs = np.concatenate([Xs, Vs], axis=-1).transpose(1, 0, 2).copy()
            tr = Trajectories(obs, Us.transpose(1, 0, 2).copy(), rewards.T.copy())
        return RolloutResult(
            returns=np.cumsum(rewards, axis=0)[-1],  # sequential: the same sum for any batch
            success=(s_depth if cfg.success_criterion == "depth" else s_dist).copy(),
            success_depth=s_depth,
            success_distance=s_dist,
            final_error=X.copy(),
            final_distance=np.sqrt(squared_norm2(X)),
            min_distance=min_d,
            max_depth=max_depth,
            final_depth=depth[-1].copy(),
            clipped_steps=np.count_nonzero(np.any(np.abs(Us) > env.force_limit, axis=2), axis=0),
            initial_action=Us[0].copy(),
            trajectories=tr,
        )


def squared_norm2(a: np.ndarray) -> np.ndarray:
    """|a|^2 over the last axis of length 2."""
    return a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1]
