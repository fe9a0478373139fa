"""A learning task in ONE module (the extension test of the task registry): a 2-D point
mass pushed to the origin, in MuJoCo.

Scene: a sphere of mass 1 kg on two slide joints x, y (m) in the plane, joint damping
0.5 N s/m, no gravity, no obstacles; actuators: forces (f_x, f_y) in N at the centre,
clamped by MuJoCo to +-force_limit. Start (0.3, -0.2) m at rest (``start_noise`` = sigma
(m) adds N(0, sigma^2) per axis, clipped to the joint ranges +-0.5 m). Goal: the origin.
Policy step = ``frame_skip`` physics steps of ``timestep`` s; T = ``horizon`` steps.

Observation [e, v] (4,) with e = p - goal (m), v (m/s). Reward per step from the state
after it: r = -|e|^2 - 0.1 |v|^2 - 1e-3 |u|^2 (u the commanded force). Success: the final
distance |e_T| < ``success_distance`` (m); the task has no insertion depth (0.0).

Loaded by ``ES_IMPEDANCE_PLUGINS=plugins.task_pointmass es-impedance train pointmass ...``
(with tests/ on the Python path) or by importing it.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from es_impedance.envs.registration import TaskSpec, register_task
from es_impedance.envs.rollout import RolloutResult, Trajectories, run_episodes
from es_impedance.envs.task import Task, config_with_overrides
from es_impedance.exceptions import InvalidInputError

NAME = "pointmass"
GYM_ID = "es_impedance_tests/PointMass-v0"
LIMIT = 0.5  # m: the joint ranges
HORIZON = 40  # the config's default T and the registered max_episode_steps


@dataclass(frozen=True)
class PointMassConfig:
    """The point mass task's numbers (module docstring)."""

    start: tuple = (0.3, -0.2)
    start_noise: float = 0.0
    damping: float = 0.5
    force_limit: float = 5.0
    timestep: float = 0.01
    frame_skip: int = 2
    horizon: int = HORIZON
    success_distance: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        if len(self.start) != 2 or not all(abs(v) <= LIMIT for v in self.start):
            raise InvalidInputError(f"start: expected (x, y) within +-{LIMIT} m, got {self.start!r}")
        if not 0.0 <= self.start_noise <= 1.0:
            raise InvalidInputError(f"start_noise: expected a sigma in [0, 1] m, got {self.start_noise!r}")
        if self.horizon < 1 or self.frame_skip < 1:
            raise InvalidInputError("horizon, frame_skip: expected integers >= 1")


def _xml(c: PointMassConfig) -> str:
    return f"""<mujoco model="pointmass">
  <option timestep="{c.timestep}" gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" range="{-LIMIT} {LIMIT}" damping="{c.damping}"/>
      <joint name="y" type="slide" axis="0 1 0" range="{-LIMIT} {LIMIT}" damping="{c.damping}"/>
      <geom type="sphere" size="0.02" mass="1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrllimited="true" ctrlrange="{-c.force_limit} {c.force_limit}"/>
    <motor joint="y" ctrllimited="true" ctrlrange="{-c.force_limit} {c.force_limit}"/>
  </actuator>
</mujoco>"""


def _reward(e, v, u) -> np.ndarray:
    return -np.sum(e * e, axis=-1) - 0.1 * np.sum(v * v, axis=-1) - 1e-3 * np.sum(u * u, axis=-1)


class PointMass(Task):
    """The point mass task with the gymnasium API and the batched hooks of :class:`Task`."""

    metadata = {"render_modes": [], "render_fps": 50}
    dim = 2

    def __init__(self, config: PointMassConfig | None = None, **overrides) -> None:
        super().__init__()
        self.config = config = config_with_overrides(config, overrides, PointMassConfig)
        self.model = mujoco.MjModel.from_xml_string(_xml(config))
        self.data = mujoco.MjData(self.model)
        self.horizon = config.horizon
        lim = config.force_limit
        self.action_space = gym.spaces.Box(-lim, lim, shape=(2,), dtype=np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
        self._pools: dict[int, list] = {}
        self._t, self._started, self._clipped = 0, False, 0

    @property
    def goal_point(self) -> np.ndarray:
        return np.zeros(2)

    # ------------------------------------------------------------------ starts
    def nominal_starts(self) -> np.ndarray:
        return np.array([self.config.start])

    def draw_starts(self, rng, k, first=0) -> np.ndarray:
        base = np.tile(self.nominal_starts(), (k, 1))
        if self.config.start_noise == 0.0:
            return base
        return np.clip(base + self.config.start_noise * rng.standard_normal((k, 2)), -LIMIT, LIMIT)

    def check_starts(self, starts) -> np.ndarray:
        arr = np.asarray(starts, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.isfinite(arr).all() or np.any(np.abs(arr) > LIMIT):
            raise InvalidInputError(f"starts: expected (E, 2) finite positions within +-{LIMIT} m, got "
                                    f"{np.shape(starts)}")
        return np.ascontiguousarray(arr)

    # ------------------------------------------------------------------ batched hooks
    def episode_batch(self, starts, slot=0, record=False) -> "_Batch":
        pool = self._pools.setdefault(slot, [])
        while len(pool) < starts.shape[0]:
            pool.append(mujoco.MjData(self.model))
        return _Batch(self, pool[: starts.shape[0]], starts)

    def initial_action_within_limits(self, policy, thetas=None, offsets=None, starts=None) -> np.ndarray:
        pop = self.population(policy, thetas, offsets, NAME)
        starts = self.nominal_starts() if starts is None else self.check_starts(starts)
        P, K = pop.size, starts.shape[0]
        u = pop.repeat(K).action(np.tile(starts, (P, 1)), np.zeros((P * K, 2)))
        return np.all(np.abs(u) <= self.config.force_limit, axis=1).reshape(P, K).all(axis=1)

    def rollout_population(self, policy, thetas=None, seed=None, *, record=False, member_offset=0, threads=1):
        pop = self.population(policy, thetas, None, NAME)
        return run_episodes(self, pop, np.tile(self.nominal_starts(), (pop.size, 1)), record=record, threads=threads)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        start = self.draw_starts(self.np_random, 1)[0]
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = start
        mujoco.mj_forward(self.model, self.data)
        self._t, self._started, self._clipped = 0, True, 0
        return self._obs(), self._info()

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    def _info(self) -> dict:
        d = float(np.linalg.norm(self.data.qpos))
        return {"distance": d, "success": d < self.config.success_distance, "max_insertion_depth": 0.0,
                "clipped_steps": self._clipped}

    def step(self, action):
        if not self._started or self._t >= self.horizon:
            raise InvalidInputError("step: call reset() first (and again after the last step)")
        u = np.asarray(action, dtype=np.float64).reshape(2)
        self._clipped += int(np.any(np.abs(u) > self.config.force_limit))
        self.data.ctrl[:] = u
        mujoco.mj_step(self.model, self.data, nstep=self.config.frame_skip)
        self._t += 1
        obs = self._obs()
        return obs, float(_reward(obs[:2], obs[2:], u)), False, self._t >= self.horizon, self._info()


class _Batch:
    """E point masses in lockstep (the rollout driver's hooks)."""

    def __init__(self, env: PointMass, datas, starts) -> None:
        self.env, self.datas, T, E = env, datas, env.horizon, starts.shape[0]
        for d, p in zip(datas, starts):
            mujoco.mj_resetData(env.model, d)
            d.qpos[:] = p
            mujoco.mj_forward(env.model, d)
        self.X, self.V, self.U = np.empty((T + 1, E, 2)), np.zeros((T + 1, E, 2)), np.empty((T, E, 2))
        self.X[0], self.t = starts, 0

    def observe(self):
        return self.X[self.t], self.V[self.t]

    def step(self, U) -> None:
        env, t = self.env, self.t
        self.U[t] = U
        for p, d in enumerate(self.datas):
            d.ctrl[:] = U[p]
            mujoco.mj_step(env.model, d, env.config.frame_skip)
            self.X[t + 1, p], self.V[t + 1, p] = d.qpos, d.qvel
        self.t = t + 1

    def finish(self, record: bool) -> RolloutResult:
        X, V, U, cfg = self.X, self.V, self.U, self.env.config
        rewards = _reward(X[1:], V[1:], U)  # (T, E)
        dist = np.linalg.norm(X, axis=2)
        success = dist[-1] < cfg.success_distance
        E = X.shape[1]
        tr = None
        if record:
            tr = Trajectories(np.concatenate([X, V], axis=-1).transpose(1, 0, 2).copy(), U.transpose(1, 0, 2).copy(),
                              rewards.T.copy())
        return RolloutResult(
            returns=np.cumsum(rewards, axis=0)[-1], success=success, success_depth=np.zeros(E, dtype=bool),
            success_distance=success.copy(), final_error=X[-1].copy(), final_distance=dist[-1].copy(),
            min_distance=dist.min(axis=0), max_depth=np.zeros(E), final_depth=np.zeros(E),
            clipped_steps=np.count_nonzero(np.any(np.abs(U) > cfg.force_limit, axis=2), axis=0),
            initial_action=U[0].copy(), trajectories=tr)


SPEC = register_task(TaskSpec(
    name=NAME, gym_id=GYM_ID, env=PointMass, config=PointMassConfig,
    policy_kwargs={"dim": 2, "icnn_hidden": [8], "damping_hidden": [4]},
    default_init_std=0.3, noise_field="start_noise", noise_unit="m", noise_per="per axis",
    robust_starts=2, robust_noise=0.02, robust_min_std=0.02, robust_validation=0, horizon=HORIZON,
))
