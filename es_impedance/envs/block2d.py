"""2-D block insertion: a block pushed by two orthogonal forces into a slot (MuJoCo).

Our own scene, built from the reference facts of the energy-shaping paper's block task
(the config, walls and MJCF in :mod:`es_impedance.envs.block_scene`):

* physics: timestep 0.01 s, RK4, gravity 0, 20 solver iterations; joint damping
  1 N s/m and armature 0.04 kg on both slide joints; frictionless contacts (condim 1),
  contact margin 0.002 m. The margin sits on the block only (walls 0): MuJoCo >= 3.5
  sums the two geoms' margins of a pair, <= 3.4 takes the larger, so this gives
  the authors' pair margin of 0.002 m under either rule. With the 2 mm clearance per side
  the slot is then just wide enough (contacts activate at the margin).
* block: box of half-sizes 0.05 x 0.048 x 0.05 m (100 x 96 mm footprint), 1 kg, on two
  slide joints x in [0, 1] m, y in [-1, 0.5] m (joint value = block-centre position).
* slot walls (centre, half-size): upper (0.4, 0.05) 0.05 x 0.1; lower (0.4, -0.25)
  0.05 x 0.1; back (0.5, -0.1) 0.05 x 0.25. The slot is x in [0.35, 0.45], y in
  [-0.15, -0.05]: 100 mm for the 96 mm block (2 mm per side), open towards -x.
* goal (block centre) (0.4, -0.1): fully inserted. Default start (0.4, -0.7), below the
  lower wall, so the path must curve around it; the authors' other starts are available
  as ``start="upper_left"`` (0.1, 0.2) and ``start="right"`` (0.9, -0.3).
* actuation: forces u = (f_x, f_y) in N at the centre of mass, limited to +-5 N by the
  actuators' ctrlrange: MuJoCo clamps a larger command, ``info["action_clipped"]`` says
  so; the policy's own force is never rescaled or squashed.
* episode: T = 200 steps, frame_skip 1 (2 s at 100 Hz); zero initial velocity.
* start distribution (robust training, :func:`Block2DInsertion.draw_starts`): ``start``
  may list several starts (``"default,upper_left,right"`` or a sequence of names and
  positions) and ``start_noise`` = sigma (m) adds N(0, sigma^2) per axis. Draw k of a
  batch uses the listed start k mod n (stratified), ``reset(seed=...)`` picks one at
  random; both from the given generator, so a seed fixes the draw. A noisy start is
  clipped to the joint ranges and redrawn while the block would overlap a wall.

Observation [e, xdot] (4,) with e = p - goal (m), xdot (m/s). Reward (per step, from the
state after the step; :mod:`es_impedance.envs.rewards`):

    r_t = -c shape(|e_t|) - 0.1 |xdot_t|^2 - 1e-3 |u_t|^2,   c = 10 on the last step, else 1

with u the commanded force (the penalty sees what the policy asked for). At the start
r = -21.3 and a policy that barely moves the block scores about -4.4e3. With
``reward_distance="geodesic"`` the position term is shape(d) with d the length of the
shortest path of the block centre to the goal around the walls instead of |e| (a block
pressed on the back wall's right face is about 1 m from the goal, not 0.2 m, and moving
down the face towards the way round is rewarded; :mod:`es_impedance.envs.geodesic`).

Success. ``insertion depth`` = how far the block's leading face (x + 0.05) is past the
slot mouth x = 0.35, counted while the block is in the slot (|y + 0.1| <= 2 mm
clearance + 5 mm tolerance, and not beyond the back wall), capped at the slot depth 0.1 m.

* ``success_depth`` (DEFAULT ``success``): the paper's criterion, max_t depth >= 25 mm.
* ``success_distance``: the authors' code criterion, min_t |e_t| < 0.025 m.

Choose with ``Block2DConfig(success_criterion="depth" | "distance")``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

from .._validation import finite_vector
from ..exceptions import InvalidInputError, NonFiniteOutputError
from .render import RENDER_MODES, CameraView, RgbArrayRendering, SceneRenderer, check_render_mode
from .render import observation_dtype as observation_dtype_of
from .render import render_size as _size
from .block_scene import BLOCK_STARTS, BLOCK_WALLS, JOINT_HIGH, JOINT_LOW, Block2DConfig, block2d_xml, start_position
from .block_scene import wall_boxes
from .block2d_batch import BlockBatch, squared_norm2
from .geodesic import GeodesicDistance
from .rollout import RolloutResult, run_episodes
from .stability import check_action_energy, check_start_clear, check_warnings
from .task import Task, config_with_overrides

__all__ = ["Block2DConfig", "Block2DInsertion", "BLOCK_STARTS", "BLOCK_WALLS", "block2d_xml"]

_LATERAL_TOLERANCE = 0.005  # m beyond the clearance that still counts as "in the slot"
_CONTACT_SLACK = 0.001  # m: the geodesic's walls are this much smaller, so a contact pressed in stays outside


class Block2DInsertion(RgbArrayRendering, Task):
    """The 2-D block insertion task with the gymnasium API (see the module docstring).

    Args:
        config: a :class:`Block2DConfig` (default: the reference task).
        **overrides: fields of the config to replace (e.g. ``start="right"``).

        render_mode: None or "rgb_array" (``render()`` returns a top view (H, W, 3) uint8;
            :mod:`es_impedance.envs.render`, needs ``MUJOCO_GL=egl`` without a display).
        observation_dtype: float64 (default) or float32 (observations and their space).
        camera: a :class:`~es_impedance.envs.render.CameraView` (default: top view of the
            workspace). render_size: (width, height) in pixels, at most 640 x 480.
        normalize_actions: False (default: the action is the force in N, the box +-5 N) or
            True: the action space is [-1, 1]^2 and u = force_limit a
            (:mod:`es_impedance.envs.task`; |a| > 1 is a force beyond the limit, clipped and
            reported as any such force).

    ``reset(seed=None, options=None)``: options may hold "start" (x, y) in m and
    "velocity" (2,) in m/s for this episode. ``step(u)``: u (2,) force in N (or normalised).
    ``rollout_population(policy, thetas)``: P energy-shaping policies at once.

    Info of ``reset`` and ``step`` (the keys marked "step" only in ``step``'s):

    ========================  =====  ======================================================
    key                       unit   meaning
    ========================  =====  ======================================================
    ``position_error``        m      (2,) e = p - goal of the block centre, now
    ``distance``              m      |e| now
    ``insertion_depth``       m      depth of the leading face in the slot now (module docstring)
    ``max_insertion_depth``   m      its maximum over the episode so far
    ``min_distance``          m      min_t |e_t| so far
    ``success_depth``         bool   max_insertion_depth >= success_depth (the paper's criterion)
    ``success_distance``      bool   min_distance < success_distance (the authors' code's)
    ``success``               bool   the one of the two that ``success_criterion`` names
    ``action_clipped``        bool   this step's force exceeded +-force_limit (MuJoCo clamps it)
    ``clipped_steps``         count  steps with a clipped force so far
    ``step``                  count  policy steps taken in the episode
    ``applied_action``        N      step: (2,) the force applied (the commanded one clipped)
    ========================  =====  ======================================================
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100}
    dim = 2
    default_camera = CameraView(lookat=(0.5, -0.25, 0.0), distance=1.75, azimuth=90.0, elevation=-90.0)

    def __init__(self, config: Block2DConfig | None = None, *, render_mode: str | None = None,
                 observation_dtype=np.float64, camera: CameraView | None = None,
                 render_size: tuple[int, int] = (480, 480), normalize_actions: bool = False, **overrides) -> None:
        super().__init__()
        self.render_mode = check_render_mode(render_mode)
        self.observation_dtype = observation_dtype_of(observation_dtype)
        self.config = config = config_with_overrides(config, overrides, Block2DConfig)
        self.model = mujoco.MjModel.from_xml_string(block2d_xml(config))
        self.data = mujoco.MjData(self.model)
        self.goal = np.array(config.goal, dtype=np.float64)
        self.force_limit = float(config.force_limit)
        self.horizon = config.horizon
        self.reward_fn = config.reward
        self._walls = wall_boxes(config)  # (3, 2, 2): centres at which the block overlaps a wall
        self.geodesic = (GeodesicDistance(self.goal, wall_boxes(config, _CONTACT_SLACK))
                         if config.reward_distance == "geodesic" else None)
        lim = self.force_limit
        self.action_space = gym.spaces.Box(-lim, lim, shape=(2,), dtype=np.float64)
        self.set_action_normalization(normalize_actions)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=self.observation_dtype)
        self.scene_renderer = SceneRenderer(self.model, self.default_camera if camera is None else camera, *_size(render_size))
        # 1 / (policy step) frames per second: a video of the episode plays in real time
        self.metadata = {**self.metadata, "render_fps": 1.0 / (config.timestep * config.frame_skip)}
        (ux, uy), (sx, sy) = BLOCK_WALLS["upper"]
        (lx, ly), (_, lsy) = BLOCK_WALLS["lower"]
        (bx, _), (bsx, _) = BLOCK_WALLS["back"]
        self.slot_mouth_x = ux - sx
        self.slot_center_y = 0.5 * ((uy - sy) + (ly + lsy))
        self.slot_depth = (bx - bsx) - self.slot_mouth_x
        half_gap = 0.5 * ((uy - sy) - (ly + lsy))
        self.lateral_tolerance = max(half_gap - config.block_half_size[1], 0.0) + _LATERAL_TOLERANCE
        self._pools: dict[int, list[mujoco.MjData]] = {}  # rollout-driver slot -> MjData pool
        self._t = 0
        self._min_dist = math.inf
        self._max_depth = 0.0
        self._clipped = 0
        self._started = False

    # ------------------------------------------------------------------ task facts
    @property
    def goal_point(self) -> np.ndarray:
        """The goal of the block centre (m)."""
        return self.goal

    def insertion_depth(self, pos) -> np.ndarray:
        """Depth (m) of the block's leading face past the slot mouth, for block-centre
        positions pos (..., 2); 0 when the block is not in the slot (laterally off it, or
        beyond the back wall)."""
        pos = np.asarray(pos, dtype=np.float64)
        front = pos[..., 0] + self.config.block_half_size[0]
        depth = front - self.slot_mouth_x
        inside = (np.abs(pos[..., 1] - self.slot_center_y) <= self.lateral_tolerance) & (
            depth <= self.slot_depth + _LATERAL_TOLERANCE
        )
        return np.where(inside, np.clip(depth, 0.0, self.slot_depth), 0.0)

    def reward_distance2(self, e, e2=None):
        """d^2 (m^2) of the reward's position term at errors e = p - goal (..., 2): |e|^2
        (``e2`` when the caller has it), or the squared geodesic distance
        (``config.reward_distance``)."""
        if self.geodesic is None:
            return squared_norm2(np.asarray(e)) if e2 is None else e2
        d = self.geodesic(np.asarray(e) + self.goal)
        return d * d

    def initial_observation(self, start=None) -> np.ndarray:
        """[start - goal, 0] (4,) for ``start`` (default the configured (first) one)."""
        p = np.array(self.config.start_set[0] if start is None else start_position(start))
        return np.concatenate([p - self.goal, np.zeros(2)])

    def nominal_starts(self) -> np.ndarray:
        """(n, 2) the configured starts without noise (m)."""
        return np.array(self.config.start_set, dtype=np.float64)

    def draw_starts(self, rng: np.random.Generator, k: int, first: int = 0) -> np.ndarray:
        """(k, 2) starts from the configured distribution (module docstring): draw i uses
        the listed start (first + i) mod n plus N(0, start_noise^2) per axis, clipped to
        the joint ranges and redrawn (same generator) while the block overlaps a wall."""
        base = self.nominal_starts()[(first + np.arange(k)) % len(self.config.start_set)]
        sigma = self.config.start_noise
        if sigma == 0.0:
            return base
        out = np.empty_like(base)
        for i in range(k):
            for _ in range(1000):
                p = np.clip(base[i] + sigma * rng.standard_normal(2), JOINT_LOW, JOINT_HIGH)
                if not self._overlaps_wall(p):
                    break
            else:
                raise InvalidInputError(f"start_noise: {sigma} m puts the block inside a wall in 1000 draws; use less noise")
            out[i] = p
        return out

    def _overlaps_wall(self, pos) -> bool:
        return bool(((self._walls[:, 0] < pos) & (pos < self._walls[:, 1])).all(axis=1).any())

    def check_starts(self, starts) -> np.ndarray:
        """(E, 2) checked block-centre starts (m) within the joint ranges."""
        arr = np.asarray(starts, dtype=np.float64) if not isinstance(starts, str) else None
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or not np.isfinite(arr).all():
            raise InvalidInputError(f"starts: expected (E, 2) finite block-centre positions (m), got {np.shape(starts)}")
        if np.any(arr < JOINT_LOW) or np.any(arr > JOINT_HIGH):
            raise InvalidInputError("starts: expected x in [0, 1] and y in [-1, 0.5] (the joint ranges, m)")
        return np.ascontiguousarray(arr)

    def initial_action_within_limits(self, policy, thetas=None, offsets=None, starts=None) -> np.ndarray:
        """(P,) bool: |u_i(x0, 0)| <= force_limit on both axes for each member at every
        start of ``starts`` (K, 2) (default: the configured first start): the authors'
        rejection test for CEM samples. ``policy`` may be a prepared Population."""
        pop = self.population(policy, thetas, offsets, "block2d")
        starts = self.nominal_starts()[:1] if starts is None else self.check_starts(starts)
        P, K = pop.size, starts.shape[0]
        u = pop.repeat(K).action(np.tile(starts - self.goal, (P, 1)), np.zeros((P * K, 2)))
        return np.all(np.abs(u) <= self.force_limit, axis=1).reshape(P, K).all(axis=1)

    # ------------------------------------------------------------------ gymnasium API
    def reset_data(self, data: mujoco.MjData, start, velocity) -> None:
        """Reset ``data`` to the block at ``start`` (m) with ``velocity`` (m/s)."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = start
        data.qvel[:] = velocity
        mujoco.mj_forward(self.model, data)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"start", "velocity"}
        if unknown:
            raise InvalidInputError(f"options: expected keys 'start' and/or 'velocity', got {sorted(unknown)}")
        if "start" in options:
            start = np.array(start_position(options["start"]))
        elif self.config.start_noise or len(self.config.start_set) > 1:
            pick = int(self.np_random.integers(len(self.config.start_set)))
            start = self.draw_starts(self.np_random, 1, first=pick)[0]
        else:
            start = np.array(self.config.start_set[0])
        vel = np.zeros(2) if options.get("velocity") is None else finite_vector(options["velocity"], "options['velocity']", 2)
        self.reset_data(self.data, start, vel)
        check_start_clear(self.model, self.data, "options['start']" if "start" in options else "config.start")
        self._t = 0
        self._min_dist = float(np.linalg.norm(start - self.goal))
        self._max_depth = float(self.insertion_depth(start))
        self._clipped = 0
        self._started = True
        obs = self._obs()
        return obs.astype(self.observation_dtype, copy=False), self._info(obs, False)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos - self.goal, self.data.qvel])

    def step(self, action):
        if not self._started:
            raise InvalidInputError("step: call reset() before step()")
        if self._t >= self.horizon:
            raise InvalidInputError(f"step: the episode ended after {self.horizon} steps; call reset()")
        u = self.physical_action(action)
        check_action_energy(u)
        clipped = bool(np.any(np.abs(u) > self.force_limit))
        self.data.ctrl[:] = u
        mujoco.mj_step(self.model, self.data, nstep=self.config.frame_skip)
        check_warnings(self.data, "step")
        self._t += 1
        obs = self._obs()
        if not np.isfinite(obs).all():
            raise NonFiniteOutputError("step: the simulation produced a non-finite state")
        final = self._t >= self.horizon
        e2 = float(obs[:2] @ obs[:2])
        d2 = float(self.reward_distance2(obs[:2], e2))
        reward = float(self.reward_fn.step_reward(d2, float(obs[2:] @ obs[2:]), float(u @ u), final))
        self._min_dist = min(self._min_dist, math.sqrt(e2))
        self._max_depth = max(self._max_depth, float(self.insertion_depth(self.data.qpos)))
        self._clipped += int(clipped)
        info = self._info(obs, clipped)
        info["applied_action"] = self.data.ctrl.copy().clip(-self.force_limit, self.force_limit)
        return obs.astype(self.observation_dtype, copy=False), reward, False, final, info

    def _info(self, obs, clipped) -> dict:
        depth = float(self.insertion_depth(obs[:2] + self.goal))
        s_depth = self._max_depth >= self.config.success_depth
        s_dist = self._min_dist < self.config.success_distance
        return {
            "position_error": obs[:2].copy(),
            "distance": float(np.linalg.norm(obs[:2])),
            "insertion_depth": depth,
            "max_insertion_depth": self._max_depth,
            "min_distance": self._min_dist,
            "success_depth": bool(s_depth),
            "success_distance": bool(s_dist),
            "success": bool(s_depth if self.config.success_criterion == "depth" else s_dist),
            "action_clipped": bool(clipped),
            "clipped_steps": self._clipped,
            "step": self._t,
        }

    # ------------------------------------------------------------------ batched rollout
    def rollout_population(
        self, policy, thetas, seed=None, *, record: bool = False, member_offset: int = 0, start=None,
        threads: int = 1,
    ) -> RolloutResult:
        """Closed-loop episodes of P energy-shaping policies in lockstep (the rollout
        driver :func:`~es_impedance.envs.rollout.run_episodes`).

        Args:
            policy: an ESPolicy of dim 2 (the architecture; its own parameters are unused),
                or a prepared :class:`~es_impedance.envs.rollout.Population` (thetas None).
            thetas: (P, policy.num_params) parameter vectors (or one vector (n,)).
            seed, member_offset: unused (every member starts from the configured first
                start); accepted for the common task interface.
            record: also return the trajectories.
            start: override the start (x, y) in m or a name of :data:`BLOCK_STARTS`.
            threads: worker threads (result identical to threads=1).
        Returns:
            :class:`~es_impedance.envs.rollout.RolloutResult`; member p equals the episode of
            ``reset(); step(policy.action(...))`` x T with the parameters thetas[p].
        """
        pop = self.population(policy, thetas, None, "block2d")
        p0 = np.array(self.config.start_set[0] if start is None else start_position(start))
        return run_episodes(self, pop, np.tile(p0, (pop.size, 1)), record=record, threads=threads)

    def episode_batch(self, starts: np.ndarray, slot: int = 0, record: bool = False) -> BlockBatch:
        """E MjData of worker ``slot`` in lockstep from ``starts`` (E, 2) (the rollout driver's hook)."""
        pool = self._pools.setdefault(slot, [])
        while len(pool) < starts.shape[0]:
            pool.append(mujoco.MjData(self.model))
        return BlockBatch(self, pool[: starts.shape[0]], starts)
