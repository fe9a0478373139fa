"""The peg task's episodes in lockstep: the rollout driver's hooks of
:class:`~es_impedance.envs.peg.PegInHole` (:meth:`~es_impedance.envs.task.Task.episode_batch`).

E simulations advance together (:mod:`~es_impedance.envs.member_sims`: the law and the
physics steps of a policy step in one compiled call), the law vectorised over the episodes,
with the worker's own Pinocchio data; returns and criteria are accumulated per step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import NonFiniteOutputError
from .rollout import RolloutResult, Trajectories

if TYPE_CHECKING:
    from .peg import PegInHole

__all__ = ["PegBatch"]


class PegBatch:
    """E episodes of the peg task in lockstep (module docstring)."""

    def __init__(self, env: "PegInHole", sims, Q: np.ndarray, pd, record: bool) -> None:
        self.env, self.sims, self.pd = env, sims, pd
        E, T = Q.shape[0], env.horizon
        sims.reset(Q)
        self.Q, self.Qd = np.array(Q, dtype=np.float64), np.zeros((E, env.nq))
        self.kin = env.kinematics(self.Q, self.Qd, pd)
        tip = self.kin.tip
        self.returns = np.zeros(E)
        self.min_xy = np.linalg.norm(tip[:, :2] - env.tip_goal[:2], axis=1)
        self.max_depth = env.insertion_depth(tip)
        self.clipped_steps = np.zeros(E, dtype=np.int64)
        self.u0 = None
        self.t = 0
        self.obs = self.act = self.rew = None
        if record:
            self.obs, self.act, self.rew = np.empty((E, T + 1, 6)), np.empty((E, T, 3)), np.empty((E, T))
            self.obs[:, 0, :3], self.obs[:, 0, 3:] = self.kin.x, self.kin.law.xdot

    def observe(self):
        return self.kin.x, self.kin.law.xdot

    def step(self, U) -> None:
        env, t = self.env, self.t
        if self.u0 is None:
            self.u0 = U.copy()
        Q, Qd = self.Q, self.Qd
        clipped, m_rot = env.advance(self.sims, self.kin, U, Q, Qd, self.pd)
        if not (np.isfinite(Q).all() and np.isfinite(Qd).all()):
            raise NonFiniteOutputError("rollout: the simulation produced a non-finite state")
        kin = self.kin = env.kinematics(Q, Qd, self.pd)
        r = env.step_reward(kin, U, m_rot, t == env.horizon - 1)
        self.returns += r
        tip = kin.tip
        np.minimum(self.min_xy, np.linalg.norm(tip[:, :2] - env.tip_goal[:2], axis=1), out=self.min_xy)
        np.maximum(self.max_depth, env.insertion_depth(tip), out=self.max_depth)
        self.clipped_steps += clipped
        if self.obs is not None:
            self.obs[:, t + 1, :3], self.obs[:, t + 1, 3:] = kin.x, kin.law.xdot
            self.act[:, t], self.rew[:, t] = U, r
        self.t = t + 1

    def finish(self, record: bool) -> RolloutResult:
        self.sims.check_warnings("rollout_population")
        env, cfg = self.env, self.env.config
        e = self.kin.tip - env.tip_goal
        s_depth = self.max_depth >= cfg.success_depth
        s_dist = self.min_xy < cfg.success_distance
        return RolloutResult(
            returns=self.returns,
            success=(s_depth if cfg.success_criterion == "depth" else s_dist).copy(),
            success_depth=s_depth,
            success_distance=s_dist,
            final_error=e,
            final_distance=np.linalg.norm(e, axis=1),
            min_distance=self.min_xy,
            max_depth=self.max_depth,
            final_depth=env.insertion_depth(self.kin.tip),
            clipped_steps=self.clipped_steps,
            initial_action=self.u0,
            trajectories=Trajectories(self.obs, self.act, self.rew) if record else None,
        )
