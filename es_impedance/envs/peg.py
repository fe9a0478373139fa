"""Peg-in-hole on the 7-DOF YuMi arm (MuJoCo), translation learned, rotation held.

The scene (the peg, the hole, another arm, contacts, physics, the Pinocchio model) is
described and built in :mod:`es_impedance.envs.peg_scene`, the batched episodes are
:mod:`es_impedance.envs.peg_batch`. (Over 400 lines: the gymnasium environment and the law
vectorised over members share one scene state, the kinematics source and the law's
constants; the module keeps them together, and this docstring is the task's description.)

Control (the Cartesian ES law of :class:`~es_impedance.control.controller.CartesianESController`):

    tau = g(q) + J_p^T u + J_w^T (-k_rot vee((R_e - R_e^T)/2) - D_rot w) - D_q qdot

u (N) is the translational force of the learned policy (the gymnasium action), x = p - p*
the control frame's position error (default frame: the peg tip; ``control_frame=
"flange"`` uses the controller's usual tool frame at the flange, the tip then follows
from the peg geometry), k_rot = 4 N m/rad, D_rot the controller's default
sqrt(lambda_max(Lambda_rot) k_rot), D_q = 0.1 N m s/rad. MuJoCo clamps tau to the
actuators' torque limits (+-30, +-30, [-20, 30], +-10, +-5, +-5, +-5 N m) and
``info["torque_clipped"]`` says when.

Rates. The policy acts at 20 Hz (frame_skip 5 at 0.01 s, T = 200: a 10 s episode), as
the authors' setup. ``inner_loop="physics"`` (default) holds u over the 5 physics steps
but re-evaluates the rest of the law (gravity, rotational spring-damper, joint damping,
J^T with the current Jacobian) at every physics step (100 Hz), like an impedance
controller running under a slower policy. ``inner_loop="hold"`` holds the whole torque
for 5 steps (the authors' zero-order hold): with our YuMi model's light wrist the
rotational damper then limit-cycles (wrist joint speeds of ~3 rad/s measured with a
fresh policy), which is why it is not the default.

Observation [x, xdot] (6,): control-frame position error (m) and velocity J_p qdot (m/s).
Reward per step (state after the step; :mod:`es_impedance.envs.rewards`):

    r = -shape(|e_tip|) - shape(theta) - 0.1 |xdot|^2 - 1e-3 (|u|^2 + |m_rot|^2)

with e_tip the peg-tip error to the goal (m), theta the rotation error angle (rad).

Success. Insertion depth = the hole's top z minus the tip's z while the tip is inside
the opening (|tip_xy - centre_xy|_inf <= half width; a round hole: |tip_xy - centre_xy|_2 <=
radius), in [0, 0.04] m.

* ``success_depth`` (DEFAULT ``success``): the paper's criterion, max_t depth >= 35 mm.
* ``success_distance``: the authors' code criterion, min_t |tip_xy - goal_xy| < 4 mm.

Start: the tip at ``hole_position + start_offset`` = 0.1 m beside and 0.1 m above the
opening, gripper pointing down, solved by inverse kinematics from the home pose;
``initial_joint_noise`` = sigma (rad) adds N(0, sigma^2) to every joint (clipped to
the limits), drawn per episode (gymnasium: from ``reset(seed=...)``; batched: member p of
a population uses numpy ``default_rng([seed, p])``). Goal: the tip at the hole's floor
centre (``goal_depth`` = 0.04 m below the opening).
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import mujoco
import numpy as np

from .chain import HingeChain
from .._validation import (
    is_numeric,
    positive_float,
    positive_vector,
    require_positive_number,
    spd_matrix,
)
from ..control.controller import CartesianESController
from ..control.law import Kinematics, default_rot_damping, law_torque, tool_kinematics
from ..exceptions import ESImpedanceError, InvalidInputError, NonFiniteOutputError
from ..policy.es_policy import ESPolicy
from .render import RENDER_MODES, CameraView, RgbArrayRendering, SceneRenderer, check_render_mode
from .render import observation_dtype as observation_dtype_of
from .render import render_size as _size
from .peg_scene import HOLE_BELOW_TOOL, PHYSICAL_HOLE, PegConfig, build_peg_scene, hole_under_tool
from .peg_batch import PegBatch
from .rollout import RolloutResult, run_episodes
from .member_sims import MemberSims
from .stability import check_action_energy, check_start_clear, check_warnings
from .task import Task, config_with_overrides

__all__ = ["HOLE_BELOW_TOOL", "PHYSICAL_HOLE", "PegConfig", "PegInHole", "build_peg_scene", "hole_under_tool"]


class PegInHole(RgbArrayRendering, Task):
    """Peg-in-hole with the YuMi arm, gymnasium API (see the module docstring).

    Args:
        config: a :class:`PegConfig`; ``**overrides`` replace its fields.

        action_bound: None (default: the action space is unbounded, the policy's force is
            applied as it is) or a bound b > 0 in N: the action space is the box [-b, b]^3
            (what stable-baselines3 and most RL libraries need) and a larger commanded force
            is clipped to it, reported by ``info["action_clipped"]`` (the reward's effort
            penalty sees the commanded force, as on the block task).
        render_mode: None or "rgb_array" (``render()``: a view of the arm and the hole,
            (H, W, 3) uint8; needs ``MUJOCO_GL=egl`` without a display).
        observation_dtype: float64 (default) or float32 (observations and their space).
        camera: a :class:`~es_impedance.envs.render.CameraView`. render_size: (width,
            height) in pixels, at most 640 x 480.
        normalize_actions: False (default) or True: the action space is [-1, 1]^3 and
            u = action_bound a (:mod:`es_impedance.envs.task`); needs ``action_bound``
            (an unbounded box has no [-1, 1] image: InvalidInputError).

    ``reset(seed=None, options=None)``: options may hold "qpos" (7,) initial joints (rad).
    ``step(u)``: u (3,) translational force (N) of the control frame (or normalised).

    Info of ``reset`` and ``step`` (the keys marked "step" only in ``step``'s):

    ========================  =====  ======================================================
    key                       unit   meaning
    ========================  =====  ======================================================
    ``tip_error``             m      (3,) peg tip - its goal (the hole's floor centre), now
    ``distance``              m      |tip_error| now
    ``rotation_error``        rad    angle of R R*^T of the control frame now
    ``insertion_depth``       m      depth of the tip below the opening now (module docstring)
    ``max_insertion_depth``   m      its maximum over the episode so far
    ``min_xy_distance``       m      min_t |tip_xy - goal_xy| so far
    ``success_depth``         bool   max_insertion_depth >= success_depth (the paper's criterion)
    ``success_distance``      bool   min_xy_distance < success_distance (the authors' code's)
    ``success``               bool   the one of the two that ``success_criterion`` names
    ``torque_clipped``        bool   a joint torque of this step hit its actuator limit
    ``action_clipped``        bool   this step's force exceeded ``action_bound`` (clipped to it)
    ``clipped_steps``         count  steps with a clipped torque so far
    ``step``                  count  policy steps taken in the episode
    ``applied_action``        N      step: (3,) the force applied (the commanded one clipped)
    ========================  =====  ======================================================
    ``rollout_population(policy, thetas, seed)``: P energy-shaping policies at once.
    ``controller(policy)``: a CartesianESController with this task's settings.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}
    dim = 3

    def __init__(self, config: PegConfig | None = None, *, action_bound: float | None = None,
                 render_mode: str | None = None, observation_dtype=np.float64, camera: CameraView | None = None,
                 render_size: tuple[int, int] = (480, 480), normalize_actions: bool = False, **overrides) -> None:
        super().__init__()
        self.render_mode = check_render_mode(render_mode)
        self.observation_dtype = observation_dtype_of(observation_dtype)
        if action_bound is not None:
            require_positive_number(action_bound, "action_bound")
            action_bound = float(action_bound)
        self.action_bound = action_bound
        self.config = config = config_with_overrides(config, overrides, PegConfig)
        self.model, self.robot = build_peg_scene(config)
        self.data = mujoco.MjData(self.model)
        self.nq = self.robot.nq
        self.horizon = config.horizon
        self.reward_fn = config.reward
        self.goal_rotation = np.array(config.tool_rotation)
        hole = np.array(config.hole_position)
        self.hole_position = hole
        self.tip_goal = hole - np.array([0.0, 0.0, config.goal_depth])
        self.tip_start = hole + np.array(config.start_offset)
        # Control-frame position = tip - R r_tip (r_tip: tip in the control frame's axes).
        self._r_tip = np.zeros(3) if config.control_frame == "tip" else np.array([0.0, 0.0, config.tip_offset])
        self.goal_position = self.tip_goal - self.goal_rotation @ self._r_tip
        start_ctrl = self.tip_start - self.goal_rotation @ self._r_tip
        self.q_start = self.robot.ik(start_ctrl, self.goal_rotation)
        self.rot_stiffness = positive_float(config.rot_stiffness, "rot_stiffness")
        rot_damping = default_rot_damping(self.robot, self.rot_stiffness) if config.rot_damping is None else config.rot_damping
        self.rot_damping = spd_matrix(rot_damping, "rot_damping")
        self.joint_damping = positive_vector(config.joint_damping, "joint_damping", self.robot.nq)
        self.torque_lower = np.array(self.robot.torque_lower)
        self.torque_upper = np.array(self.robot.torque_upper)
        self._pm = self.robot.pin_model
        self._pd = self._pm.createData()
        self._fid = self.robot.tool_frame_id
        b = np.inf if action_bound is None else action_bound
        self.action_space = gym.spaces.Box(-b, b, shape=(3,), dtype=np.float64)
        self.set_action_normalization(normalize_actions)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=self.observation_dtype)
        if camera is None:
            mid = 0.5 * (self.tip_goal + self.tip_start)
            camera = CameraView(lookat=(mid[0], mid[1], mid[2] + 0.05), distance=0.85, azimuth=150.0, elevation=-20.0)
        self.scene_renderer = SceneRenderer(self.model, camera, *_size(render_size))
        self.metadata = {**self.metadata, "render_fps": 1.0 / (config.timestep * config.frame_skip)}
        self._sims = MemberSims(self.model, 1, [self.data])  # the single environment's simulation
        self._pools: dict[int, MemberSims] = {}  # rollout-driver slot -> its simulations (threads never share)
        self._pin_datas: dict = {}  # rollout-driver slot -> Pinocchio data (threads never share one)
        try:
            self.chain = HingeChain(self.model, self.robot.tool_site_id, gravity=config.gravity)
        except ESImpedanceError:
            self.chain = None  # not a hinge tree: Pinocchio kinematics
        self._source = "pinocchio" if self.chain is None else "mujoco"
        #: (goal_R, D_rot, k_rot, D_q): the law's constants as HingeChain.torque and MemberSims.step_law take them
        self.law_args = (np.ascontiguousarray(self.goal_rotation), np.ascontiguousarray(np.broadcast_to(self.rot_damping, (3, 3))),
                          self.rot_stiffness, np.ascontiguousarray(self.joint_damping))
        self._started = False

    # ------------------------------------------------------------------ task facts
    @property
    def goal_point(self) -> np.ndarray:
        """The goal of the control frame's position (m)."""
        return self.goal_position

    def controller(self, policy: ESPolicy) -> CartesianESController:
        """A :class:`CartesianESController` running ``policy`` with this task's robot
        (arm + peg), goal, rotational impedance and joint damping (for deployment or
        verification; it evaluates the whole law, policy included, on every call)."""
        return CartesianESController(
            self.robot, policy, rot_stiffness=self.rot_stiffness, rot_damping=self.rot_damping,
            joint_damping=self.joint_damping, goal=(self.goal_position, self.goal_rotation),
            gravity_compensation=self.config.gravity,
        )

    def insertion_depth(self, tip) -> np.ndarray:
        """Depth (m) of the peg tip below the opening for tip positions (..., 3), while the
        tip is inside the opening; 0 otherwise; at most the hole depth."""
        tip = np.asarray(tip, dtype=np.float64)
        d = tip[..., :2] - self.hole_position[:2]
        if self.config.hole_shape == "round":
            inside = np.hypot(d[..., 0], d[..., 1]) <= self.config.hole_half_width
        else:
            inside = np.max(np.abs(d), axis=-1) <= self.config.hole_half_width
        depth = np.clip(self.hole_position[2] - tip[..., 2], 0.0, self.config.hole_depth)
        return np.where(inside, depth, 0.0)

    def initial_qpos(self, seed=None, member: int = 0) -> np.ndarray:
        """Initial joints of episode ``member`` of a population drawn with ``seed``:
        q_start + sigma N(0, I) (numpy default_rng([seed, member])), clipped to the limits."""
        sigma = self.config.initial_joint_noise
        if sigma == 0.0:
            return self.q_start.copy()
        rng = np.random.default_rng([0 if seed is None else int(seed), int(member)])
        return np.clip(self.q_start + sigma * rng.standard_normal(self.nq), self.robot.lower, self.robot.upper)

    def initial_action_within_limits(self, policy, thetas=None, offsets=None, seed=None, starts=None) -> np.ndarray:
        """(P,) bool: the joint torques of each member's law at its initial state are
        within the actuator limits (the rejection test for CEM samples). Initial states:
        every posture of ``starts`` (K, nq) for every member, or (default) member p's own
        draw ``initial_qpos(seed, p)``. ``policy`` may be a prepared Population."""
        pop = self.population(policy, thetas, offsets, "peg")
        P = pop.size
        if starts is None:
            K, Q = 1, np.stack([self.initial_qpos(seed, p) for p in range(P)])
        else:
            starts = self.check_starts(starts)
            K = starts.shape[0]
            Q, pop = np.tile(starts, (P, 1)), pop.repeat(K)
        kin = self.kinematics(Q, np.zeros_like(Q))
        U = pop.action(kin.x, kin.law.xdot)
        tau = self.torque(kin, np.zeros_like(Q), U)[0]
        ok = np.all((tau >= self.torque_lower) & (tau <= self.torque_upper), axis=1)
        return ok.reshape(P, K).all(axis=1)

    # ------------------------------------------------------------------ the law, vectorised over members
    def set_kinematics(self, source: str) -> None:
        """Where the law's kinematics come from: "mujoco" (default: one compiled batched
        call, :class:`~es_impedance.envs.chain.HingeChain`, read from the MjModel and checked
        against MuJoCo at construction) or "pinocchio" (the reference: one Pinocchio pass
        per member). Both agree to ~1e-14 per state."""
        if source not in ("mujoco", "pinocchio"):
            raise InvalidInputError(f"source: expected 'mujoco' or 'pinocchio', got {source!r}")
        if source == "mujoco" and self.chain is None:
            raise InvalidInputError(f"source: the model of {self.config.robot!r} is not a hinge tree; only 'pinocchio'")
        self._source = source

    def kinematics(self, Q, Qd, pd=None) -> "PegKinematics":
        """Per member (P rows): the law's :class:`~es_impedance.control.law.Kinematics` of the
        control frame, its position error x (P, 3) and the peg tip (P, 3). Source: the
        compiled MuJoCo-model kernel or Pinocchio (:meth:`set_kinematics`); ``pd`` is the
        caller's Pinocchio data (threads never share one)."""
        if self._source == "mujoco":
            p, R, J, g, v6 = self.chain(Q, Qd)
            law = Kinematics(p, R, J, g, v6[:, :3], v6[:, 3:])
        else:
            law = tool_kinematics(self._pm, self._pd if pd is None else pd, self._fid, Q, Qd, self.config.gravity)
        return PegKinematics(law, law.p - self.goal_position, law.p + law.R @ self._r_tip)

    def torque(self, kin: "PegKinematics", Qd, U):
        """tau (P, nq) of the law with translational force U (P, 3), and m_rot (P, 3)."""
        return law_torque(kin.law, Qd, U, self.goal_rotation, self.rot_stiffness, self.rot_damping, self.joint_damping)

    def _rotation_angle2(self, R) -> np.ndarray:
        """theta^2 of R R*^T, from |R - R*|_F^2 = 8 sin^2(theta / 2)."""
        E = R - self.goal_rotation
        s = np.sqrt(np.clip(np.einsum("pij,pij->p", E, E) / 8.0, 0.0, 1.0))
        return (2.0 * np.arcsin(s)) ** 2

    def advance(self, sims, kin, U, Q, Qd, pd=None):
        """One policy step for all members: u held, the rest of the law at the physics
        rate (inner_loop "physics") or the whole torque held ("hold"). sims: the members'
        simulations (:mod:`~es_impedance.envs.member_sims`); Q, Qd (P, nq) hold the members'
        current state and receive the new one. Returns (clipped (P,) bool, m_rot (P, 3) at
        the start of the step)."""
        fs = self.config.frame_skip
        lo, hi = self.torque_lower, self.torque_upper
        if self.config.inner_loop == "physics" and self._source == "mujoco":
            return sims.step_law(self.chain, self.law_args, U, Q, Qd, fs, lo, hi)
        tau, m_rot0 = self.torque(kin, Qd, U)
        if self.config.inner_loop == "hold":
            sims.step(tau, Q, Qd, fs)
            return np.any((tau < lo) | (tau > hi), axis=1), m_rot0
        law = lambda Q, Qd: self.torque(self.kinematics(Q, Qd, pd), Qd, U)  # noqa: E731 - Pinocchio kinematics
        return sims.step_law_reference(law, Q, Qd, fs, lo, hi, first=(tau, m_rot0))

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if set(options) - {"qpos"}:
            raise InvalidInputError(f"options: expected only the key 'qpos', got {sorted(set(options) - {'qpos'})}")
        if "qpos" in options:
            q = self.robot.check_q(options["qpos"], "options['qpos']")
            if not self.robot.within_limits(q):
                i = int(np.argmax(np.maximum(self.robot.lower - q, q - self.robot.upper)))
                raise InvalidInputError(
                    f"options['qpos']: joint {self.robot.joint_names[i]} at {q[i]:.6g} rad is outside its limits "
                    f"[{self.robot.lower[i]:.4f}, {self.robot.upper[i]:.4f}] rad")
        else:
            sigma = self.config.initial_joint_noise
            q = self.q_start.copy()
            if sigma:
                q = np.clip(q + sigma * self.np_random.standard_normal(self.nq), self.robot.lower, self.robot.upper)
        self._sims.reset(q[None])
        check_start_clear(self.model, self.data, "options['qpos']" if "qpos" in options else "start")
        self._kin = self.kinematics(q[None], np.zeros((1, self.nq)))
        self._t = 0
        self._clipped = 0
        tip = self._kin.tip[0]
        self._min_xy = float(np.linalg.norm(tip[:2] - self.tip_goal[:2]))
        self._max_depth = float(self.insertion_depth(tip))
        self._started = True
        obs = self._obs()
        return obs, self._info(False)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._kin.x[0], self._kin.law.xdot[0]]).astype(self.observation_dtype, copy=False)

    def step(self, action):
        if not self._started:
            raise InvalidInputError("step: call reset() before step()")
        if self._t >= self.horizon:
            raise InvalidInputError(f"step: the episode ended after {self.horizon} steps; call reset()")
        u = self.physical_action(action)
        check_action_energy(u)
        applied = u if self.action_bound is None else np.clip(u, -self.action_bound, self.action_bound)
        action_clipped = bool(np.any(applied != u))
        Q, Qd = self.data.qpos[None].copy(), self.data.qvel[None].copy()
        clipped, m_rot = self.advance(self._sims, self._kin, applied[None], Q, Qd)
        q, qd = Q[0], Qd[0]
        check_warnings(self.data, "step")
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise NonFiniteOutputError("step: the simulation produced a non-finite state")
        self._kin = self.kinematics(q[None], qd[None])
        self._t += 1
        final = self._t >= self.horizon
        r = self.step_reward(self._kin, u[None], m_rot, final)[0]
        tip = self._kin.tip[0]
        self._min_xy = min(self._min_xy, float(np.linalg.norm(tip[:2] - self.tip_goal[:2])))
        self._max_depth = max(self._max_depth, float(self.insertion_depth(tip)))
        self._clipped += int(clipped[0])
        info = self._info(bool(clipped[0]))
        info["action_clipped"] = action_clipped
        info["applied_action"] = applied.copy()
        return self._obs(), float(r), False, final, info

    def step_reward(self, kin, U, m_rot, final):
        """(P,) rewards of a step (module docstring) from the state after it (kin), the forces U
        (P, 3), the rotational moments m_rot (P, 3); ``final``: the episode's last step."""
        tip, R, xdot = kin.tip, kin.law.R, kin.law.xdot
        e = tip - self.tip_goal
        act2 = np.einsum("pi,pi->p", U, U) + np.einsum("pi,pi->p", m_rot, m_rot)
        return self.reward_fn.step_reward(np.einsum("pi,pi->p", e, e), np.einsum("pi,pi->p", xdot, xdot), act2,
                                          final, self._rotation_angle2(R))

    def _info(self, clipped) -> dict:
        tip = self._kin.tip[0]
        s_depth = self._max_depth >= self.config.success_depth
        s_dist = self._min_xy < self.config.success_distance
        return {
            "tip_error": tip - self.tip_goal,
            "distance": float(np.linalg.norm(tip - self.tip_goal)),
            "rotation_error": float(np.sqrt(self._rotation_angle2(self._kin.law.R)[0])),
            "insertion_depth": float(self.insertion_depth(tip)),
            "max_insertion_depth": self._max_depth,
            "min_xy_distance": self._min_xy,
            "success_depth": bool(s_depth),
            "success_distance": bool(s_dist),
            "success": bool(s_depth if self.config.success_criterion == "depth" else s_dist),
            "torque_clipped": bool(clipped),
            "action_clipped": False,
            "clipped_steps": self._clipped,
            "step": self._t,
        }

    # ------------------------------------------------------------------ batched rollout
    def rollout_population(self, policy, thetas=None, seed=None, *, record: bool = False, member_offset: int = 0,
                           threads: int = 1) -> RolloutResult:
        """Closed-loop episodes of P energy-shaping policies in lockstep (the rollout
        driver :func:`~es_impedance.envs.rollout.run_episodes`).

        Args:
            policy: an ESPolicy of dim 3 (the architecture; its own parameters are unused),
                or a prepared :class:`~es_impedance.envs.rollout.Population` (thetas None).
            thetas: (P, policy.num_params) parameter vectors (or one vector (n,)).
            seed: seed of the initial joint noise (member p uses default_rng([seed, p +
                member_offset])); irrelevant when initial_joint_noise = 0.
            record: also return the trajectories.
            member_offset: index of thetas[0] in a larger population (for workers that
                evaluate a slice, so the draws do not depend on the split).
            threads: worker threads (result identical to threads=1).
        Returns:
            :class:`~es_impedance.envs.rollout.RolloutResult` (error and distances of the
            peg tip; final_error is the tip error).
        """
        pop = self.population(policy, thetas, None, "peg")
        Q = np.stack([self.initial_qpos(seed, member_offset + p) for p in range(pop.size)])
        return run_episodes(self, pop, Q, record=record, threads=threads)

    def nominal_starts(self) -> np.ndarray:
        """(1, nq) the start posture without noise (rad)."""
        return self.q_start[None].copy()

    def draw_starts(self, rng: np.random.Generator, k: int, first: int = 0) -> np.ndarray:
        """(k, nq) start postures from the configured distribution: q_start + sigma
        N(0, I) per joint (sigma = initial_joint_noise, rad), clipped to the joint limits
        (``first`` is unused: the peg has one nominal start)."""
        sigma = self.config.initial_joint_noise
        base = np.tile(self.q_start, (k, 1))
        if sigma == 0.0:
            return base
        return np.clip(base + sigma * rng.standard_normal((k, self.nq)), self.robot.lower, self.robot.upper)

    def check_starts(self, starts) -> np.ndarray:
        """(E, nq) checked start postures (rad) within the joint limits."""
        arr = np.asarray(starts, dtype=np.float64) if is_numeric(starts) else None
        if arr is None or arr.ndim != 2 or arr.shape[1] != self.nq or not np.isfinite(arr).all():
            raise InvalidInputError(f"starts: expected (E, {self.nq}) finite joint postures (rad), got {np.shape(starts)}")
        if np.any(arr < self.robot.lower - 1e-12) or np.any(arr > self.robot.upper + 1e-12):
            raise InvalidInputError("starts: expected joint postures within the robot's joint limits")
        return np.ascontiguousarray(arr)

    def episode_batch(self, starts: np.ndarray, slot: int = 0, record: bool = False) -> PegBatch:
        """E simulations of worker ``slot`` in lockstep from ``starts`` (E, nq) (the rollout driver's hook)."""
        E = starts.shape[0]
        sims = self._pools.get(slot)
        if sims is None or sims.size < E:
            sims = self._pools[slot] = MemberSims(self.model, E)
        elif sims.size > E:
            sims = sims.head(E)
        if slot not in self._pin_datas:
            self._pin_datas[slot] = self._pm.createData()
        return PegBatch(self, sims, starts, self._pin_datas[slot], record)


# ---------------------------------------------------------------------- helpers
class PegKinematics(NamedTuple):
    """Batched state of the peg task's law: ``law`` (the controller's Kinematics of the
    control frame), ``x`` = p - p* (P, 3) in m, ``tip`` the peg tip position (P, 3) in m."""

    law: Kinematics
    x: np.ndarray
    tip: np.ndarray
