"""Cartesian energy-shaping impedance control of an arm (Jacobian transpose).

    tau = g(q) + J_p^T u(p - p*, J_p qdot) + J_w^T m_rot(R, w) - D_q qdot
          [+ tau_posture(q)] [+ tau_limits(q)]                       then [saturation]

* u is any :class:`~es_impedance.ESPolicy` of dim 3 (translation, N), x = p - p* in m.
* Rotation: the smooth trace potential V_rot = k_rot (1 - cos theta) and its moment m_rot
  (almost globally convergent, globally passive; see :mod:`es_impedance.control.law`,
  which holds the law's kinematics and torque functions).
* D_q > 0 (N m s/rad) damps the null space of a redundant (7-DOF) arm.
* Any arm with nq >= 3 joints: for nq < 6 some tool directions cannot be controlled (the
  controller's ``uncontrollable`` twists, named in a warning); for nq = 6 there is no
  null space (``null_space_dim`` = 0).
* g(q) from Pinocchio (the MJCF the simulator uses).

Storage function (J):

    V = V_d(p - p*) + V_rot(R) + 1/2 qdot^T M(q) qdot  [+ V_posture(q)] [+ V_limits(q)]
    dV/dt = -xdot^T D xdot - w^T D_rot w - qdot^T D_q qdot + qdot^T tau_ext <= qdot^T tau_ext

The optional terms (:class:`PostureTerm`, :class:`JointLimitTerm`, torque limits) and
which of them keep this inequality: :mod:`es_impedance.control.terms`. Moving goals and
stiffness paid from an energy tank: :mod:`es_impedance.control.goal_motion`.

:class:`CartesianESController` is the object over one
:class:`~es_impedance.control.model.ControllerModel` (``controller.model``: what it is,
immutable) and one :class:`~es_impedance.control.model.ControllerState`
(``controller.state``: goal, target, stiffness scale, tank, last update), computing with the
functions of :mod:`es_impedance.control.step` and :mod:`es_impedance.control.goal_motion`
in its own Pinocchio workspace; its attributes read (and, assigned, replace) the model's
settings and the state's values. The law's functions and the terms' types are re-exported
here (``from es_impedance.control.controller import ...``).

Over 400 lines on purpose: the object's whole public surface (every method and attribute
callers and subclasses rely on, each a line or a few over the functions) and, at the end,
the private names of the old layout that tests and older callers still use.
"""

from __future__ import annotations

import math

import numpy as np

from .exclusive import exclusive, new_guard
from .goal_motion import motion_step, motion_step_reference, set_goal, set_stiffness_scale
from .law import Kinematics, default_rot_damping, law_torque, rotation_error, rotation_potential, tool_kinematics
from .model import ControllerModel, Workspace, check_goal, check_state
from .state import ControllerState
from .spec import DEFAULTS
from .step import law_step, law_step_reference, law_terms
from .tank import EnergyTank, UpdateInfo
from .terms import ControlTerms, JointLimitTerm, PostureTerm, joint_term_potential, joint_term_torques, limit_excess
from .._validation import is_numeric, real_array
from ..exceptions import InvalidInputError, NonFiniteOutputError, PendingTargetWarning
from ..policy.es_policy import ESPolicy

__all__ = [
    "CartesianESController", "PostureTerm", "JointLimitTerm", "ControlTerms", "Kinematics", "tool_kinematics",
    "rotation_error", "law_torque", "limit_excess", "default_rot_damping",
]


def _model_setting(name: str, doc: str) -> property:
    """An attribute that reads the model's setting; assigning it gives the controller a
    new model with that setting (not validated, as any attribute assignment)."""
    def get(self):
        return getattr(self.model, name)

    def put(self, value) -> None:
        self.model = self.model.replace(**{name: value})
    return property(get, put, doc=doc)


def _model_fact(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.model, name), doc=doc)


def _state_value(name: str, doc: str) -> property:
    def get(self):
        return getattr(self.state, name)

    def put(self, value) -> None:
        setattr(self.state, name, value)
    return property(get, put, doc=doc)


class CartesianESController:
    """Cartesian ES impedance controller for a fixed-base arm.

    Args:
        robot: a :class:`~es_impedance.robots.RobotModel` (``es.load_robot(name)``).
        policy: translational ESPolicy with dim 3.
        rot_stiffness: k_rot (N m/rad), > 0. The authors held rotation with K_rot = 4 I.
        rot_damping: D_rot (N m s/rad), scalar > 0 or SPD (3, 3); default
            sqrt(lambda_max(Lambda_rot) k_rot) with Lambda_rot the rotational block of the
            Cartesian inertia at home (the authors' max(sqrt(M_rot K_rot))).
        joint_damping: D_q (N m s/rad), scalar or (nq,), > 0; default
            DEFAULTS.joint_damping, reduced on joints too light for it at ``rate``.
        rate: the control rate (Hz) ``update`` / ``torque`` will be called at (default
            DEFAULTS.rate, 1 kHz). The default gains are derived from it and the arm's
            inertia at home, and all gains, with the policy's certified damping and
            stiffness bounds, must keep the explicit sampled loop stable with margin
            (:mod:`es_impedance.control.sampled_data`): otherwise InvalidInputError naming
            the joint, its effective inertia, the damping, the rate and the fixes.
        strict: False: warn (SampledDataWarning) instead of refusing.
        posture, joint_limits: optional terms (see :mod:`es_impedance.control.terms`).
        torque_limits: None, "robot" (the model's actuator range) or (lower, upper) arrays.
        goal: (position (3,), rotation (3, 3)); default the tool pose at home.
        gravity_compensation: add g(q) (keep True on a real arm).
        tank: an :class:`~es_impedance.EnergyTank` (or its JSON form {"capacity", "initial",
            "fill_fraction"}, e.g. in ControllerSpec options): :meth:`set_goal` and
            :meth:`set_stiffness_scale` then set targets that :meth:`update` approaches
            as far as the tank pays (passive, see :mod:`es_impedance.control.tank`). None: goal and
            stiffness targets are approached at the rate limits alone, outside the guarantee.
        max_goal_speed: m/s (> 0, or inf: no limit): how fast the goal moves towards the
            target of :meth:`set_goal` in :meth:`update` (default DEFAULTS.max_goal_speed,
            0.25 m/s, with or without a tank).
        max_goal_angular_speed: rad/s (> 0, or inf), the same for the goal rotation (default
            1.0 rad/s).
        max_stiffness_rate: 1/s (> 0, or inf): how fast :meth:`update` moves the stiffness
            scale towards :meth:`set_stiffness_scale`'s (default 1.0: from 1 to 2 in a second).
            All three inf and no tank (``**es_impedance.control.NO_RATE_LIMITS``): targets
            apply at once, ``set_goal`` jumps. With finite limits the goal and the scale move
            in :meth:`update` only; :meth:`torque` holds the current goal (and warns once
            while a target is pending).
        feedforward: damp the velocity error to the moving goal, xdot - xdot*, w - w* ,
            instead of xdot, w (trajectory tracking); with a tank its injected power is paid
            from the tank.

    Defaults: :data:`es_impedance.control.spec.DEFAULTS`.

    Threads: the controller computes in one Pinocchio workspace, so one thread at a time
    may be inside it; a second thread entering while the first is inside raises
    :class:`~es_impedance.exceptions.ConcurrentUseError` (never a silently wrong torque).
    Use one controller (and one robot model, ``es.load_robot``) per thread; the pure
    functions of :mod:`es_impedance.control.step` compute in a workspace per thread.
    """

    def __init__(
        self,
        robot,
        policy: ESPolicy,
        *,
        rot_stiffness: float = DEFAULTS.rot_stiffness,
        rot_damping=None,
        joint_damping=None,
        posture: PostureTerm | None = None,
        joint_limits: JointLimitTerm | None = None,
        torque_limits=None,
        goal=None,
        gravity_compensation: bool = DEFAULTS.gravity_compensation,
        tank: EnergyTank | None = None,
        max_goal_speed: float | None = None,
        max_goal_angular_speed: float | None = None,
        max_stiffness_rate: float | None = None,
        feedforward: bool = False,
        rate: float | None = None,
        strict: bool = True,
    ) -> None:
        self.model = ControllerModel.build(
            robot, policy, rot_stiffness=rot_stiffness, rot_damping=rot_damping, joint_damping=joint_damping,
            posture=posture, joint_limits=joint_limits, torque_limits=torque_limits,
            gravity_compensation=gravity_compensation, max_goal_speed=max_goal_speed,
            max_goal_angular_speed=max_goal_angular_speed, max_stiffness_rate=max_stiffness_rate,
            feedforward=feedforward, with_tank=tank is not None,
            rate=rate, strict=strict, stacklevel=2)
        self.state = ControllerState.initial(self.model, goal, tank)
        self.workspace = Workspace(self.model)
        self._use_lock = new_guard()  # one thread at a time in the workspace (see es_impedance.control.exclusive)
        self._pending_warned = False

    @classmethod
    def from_model(cls, model: ControllerModel, state: ControllerState | None = None) -> "CartesianESController":
        """The object over ``model`` and ``state`` (default: the initial state, goal at
        home, no tank); the state is used, not copied."""
        c = object.__new__(cls)
        c.model = model
        c.state = ControllerState.initial(model) if state is None else state
        c.workspace = Workspace(model)
        c._use_lock = new_guard()
        c._pending_warned = False
        return c

    def __copy__(self):
        """Shallow copy (as copy.copy) whose state is its own (the tank, the model and the
        workspace stay shared, so the copy and the original are one thread's)."""
        c = object.__new__(type(self))
        c.__dict__.update(self.__dict__)
        c.state = self.state.copy(share_tank=True)
        return c

    # ------------------------------------------------------------------ the model's settings and facts
    robot = _model_fact("robot", "the RobotModel")
    nq = _model_fact("nq", "number of joints")
    uncontrollable = _model_fact("uncontrollable", "(k, 6) tool twists [v; w] no joint velocity produces at home")
    null_space_dim = _model_fact("null_space_dim", "nq - rank J(q_home)")
    moves_gradually = _model_fact("moves_gradually", "set_goal sets a target that update approaches (a tank or a "
                                                     "goal speed limit was given) instead of jumping")
    policy = _model_setting("policy", "the translational ES policy u(x, xdot)")
    rot_stiffness = _model_setting("rot_stiffness", "k_rot (N m/rad)")
    rot_damping = _model_setting("rot_damping", "D_rot (3, 3) (N m s/rad)")
    joint_damping = _model_setting("joint_damping", "D_q (nq,) (N m s/rad)")
    gravity_compensation = _model_setting("gravity_compensation", "whether g(q) is added")
    posture = _model_setting("posture", "the validated PostureTerm or None")
    joint_limits = _model_setting("joint_limits", "the validated JointLimitTerm or None")
    torque_limits = _model_setting("torque_limits", "(lower, upper) torque limits (N m) or None")
    max_goal_speed = _model_setting("max_goal_speed", "goal speed limit (m/s)")
    max_goal_angular_speed = _model_setting("max_goal_angular_speed", "goal angular speed limit (rad/s)")
    max_stiffness_rate = _model_setting("max_stiffness_rate", "stiffness scale rate limit (1/s)")
    feedforward = _model_setting("feedforward", "damping on xdot - xdot*, w - w* (tracking)")
    rate = _model_fact("rate", "the control rate (Hz) the gains were checked for")
    sampled_data = _model_fact("sampled_data", "the SampledDataMargin of the gains at the rate (construction check)")

    # ------------------------------------------------------------------ the state's values
    goal_position = _state_value("goal_position", "the goal p* the law uses (m, world frame)")
    goal_rotation = _state_value("goal_rotation", "the goal rotation R* the law uses")
    target_position = _state_value("target_position", "where update moves the goal (m)")
    target_rotation = _state_value("target_rotation", "where update turns the goal rotation")
    stiffness_scale = _state_value("stiffness_scale", "stiffness scale k the law uses now (1: as learned)")
    target_stiffness_scale = _state_value("target_stiffness_scale", "the scale set_stiffness_scale asked for")
    tank = _state_value("tank", "the EnergyTank that pays goal motion and stiffness changes (None: none)")

    @property
    def last_update(self) -> UpdateInfo:
        """:class:`UpdateInfo` of the latest :meth:`update`."""
        return self.state.last_update

    def snapshot(self) -> ControllerState:
        """A copy of the state (goal, target, scale, tank level and counters, ...) for
        reruns from the same start (:meth:`restore`)."""
        return self.state.copy()

    def restore(self, snapshot: ControllerState) -> None:
        """Take the values of a :meth:`snapshot` (in place: the tank stays the same object)."""
        self.state.assign(snapshot)

    # ------------------------------------------------------------------ goal and stiffness
    def check_goal(self, position, rotation=None):
        """Validated copies (p (3,), R (3, 3)) of a goal pose (rotation None: the current
        target's); InvalidInputError naming what is wrong, or out of reach."""
        return check_goal(self.model, position, rotation, self.state.target_rotation)

    @exclusive
    def set_goal(self, position, rotation=None) -> None:
        """Set the goal pose p* (m, world frame) and R* (rotation matrix; default: keep the
        current target orientation). Raises InvalidInputError if malformed or out of reach.

        By default (goal speed limits, or a tank) this sets the TARGET: :meth:`update` moves
        the goal the law uses (``goal_position``, ``goal_rotation``) towards it, no faster
        than the speed limits and, with a tank, only as far as the tank pays. With
        NO_RATE_LIMITS and no tank the goal jumps at once. Without a tank goal motion is not
        covered by the passivity guarantee."""
        set_goal(self.model, self.state, position, rotation)

    @exclusive
    def set_stiffness_scale(self, k: float) -> None:
        """Scale k > 0 of the shaped potential V_d and the rotational stiffness (1: as
        learned). :meth:`update` moves the scale towards k at max_stiffness_rate; with a tank
        the change is paid from (an increase) or returned to (a decrease) the tank, an
        increase only as far as the tank pays; without a tank (not covered by the guarantee)
        at the rate limit alone, or at once with no limits (NO_RATE_LIMITS)."""
        set_stiffness_scale(self.model, self.state, k)

    # ------------------------------------------------------------------ control law
    @exclusive
    def kinematics(self, q, qdot) -> Kinematics:
        """:class:`Kinematics` of the tool frame at q, qdot (nq,) or (..., nq) (rad, rad/s);
        g is zero when gravity compensation is off."""
        q = real_array(q, "q") if is_numeric(q) else q
        qdot = real_array(qdot, "qdot") if is_numeric(qdot) else qdot
        if not isinstance(q, np.ndarray) or not isinstance(qdot, np.ndarray) or q.ndim == 1:
            q, qdot = self._check_state(q, qdot)
        elif (q.shape[-1] != self.nq or q.shape != qdot.shape or not (np.isfinite(q).all() and np.isfinite(qdot).all())):
            raise InvalidInputError(
                f"q, qdot: expected finite arrays of the same shape (..., {self.nq}), got {q.shape} and {qdot.shape}"
            )
        m, ws = self.model, self.workspace
        return tool_kinematics(ws.pin_model, ws.data, m.tool_frame_id, q, qdot, m.gravity_compensation)

    def _check_state(self, q, qdot):
        """:func:`~es_impedance.control.model.check_state` for this controller's model."""
        return check_state(self.model, q, qdot)

    @exclusive
    def torque(self, q, qdot) -> np.ndarray:
        """Joint torque tau (nq,) in N m at joint positions q (rad) and velocities qdot (rad/s),
        at the current goal and stiffness scale. The goal and the scale move towards the
        targets of :meth:`set_goal` / :meth:`set_stiffness_scale` in :meth:`update` only (at
        the rate limits); asked while a target is pending, ``torque`` warns once
        (:class:`~es_impedance.exceptions.PendingTargetWarning`)."""
        q, qdot = self._check_state(q, qdot)
        if not self._pending_warned and self.model.moves_gradually and self.state.has_pending_target:
            self._pending_warned = True
            import warnings

            warnings.warn(
                "torque() holds the current goal while set_goal / set_stiffness_scale targets are pending: call "
                "update(q, qdot, dt) every control period to move towards them (max_goal_speed "
                f"{self.model.max_goal_speed:g} m/s, max_goal_angular_speed {self.model.max_goal_angular_speed:g} "
                f"rad/s, max_stiffness_rate {self.model.max_stiffness_rate:g} 1/s), or build the controller with "
                "**es_impedance.control.NO_RATE_LIMITS (and no tank) for targets that apply at once",
                PendingTargetWarning, stacklevel=2)
        return self.torque_f64(q, qdot)

    @exclusive
    def torque_f64(self, q, qdot, v_ref=None) -> np.ndarray:
        """:meth:`torque` for q, qdot already float64 arrays of shape (nq,) (callers that
        produce the state themselves, e.g. the admittance virtual arm), with velocity
        feed-forward v_ref = [xdot*; w*] (6,) (None: none). Leaves the energy bookkeeping
        of the state in ``state.aux``. Non-finite input still raises: the compiled kernel
        checks it."""
        st = self.state
        return law_step(self.model, st, self.workspace, q, qdot, v_ref, st.aux)

    @exclusive
    def update(self, q, qdot, dt) -> np.ndarray:
        """The stateful control step: advance the goal, the stiffness scale and the tank by
        dt (s, the control period the torque is held for) and return the joint torque
        (nq,) in N m at joint positions q (rad) and velocities qdot (rad/s).

        With a constant goal and scale (and no feed-forward motion) the torque equals
        :meth:`torque`; the tank is credited with fill_fraction of the dissipated energy."""
        q, qdot = self._check_state(q, qdot)
        return motion_step(self.model, self.state, self.workspace, q, qdot, dt)

    @exclusive
    def update_f64(self, q, qdot, dt) -> np.ndarray:
        """:meth:`update` for q, qdot already float64 arrays (nq,) (callers that produce the
        state themselves, as :meth:`torque_f64`); non-finite states still raise (in the kernel)."""
        return motion_step(self.model, self.state, self.workspace, q, qdot, dt)

    def torque_reference(self, q, qdot) -> np.ndarray:
        """numpy implementation of :meth:`torque` (the reference for the compiled path):
        the policy's numpy action and :func:`~es_impedance.control.law.law_torque_reference`
        (as :meth:`terms`)."""
        return self.terms(q, qdot).tau

    @exclusive
    def terms(self, q, qdot) -> ControlTerms:
        """All terms of the law at (q, qdot), for analysis and verification (numpy twin)."""
        q, qdot = self._check_state(q, qdot)
        return law_terms(self.model, self.state, self.workspace, q, qdot)

    def _extra_terms(self, q, J):
        """(posture, joint-limit) torques (nq,) at q; J the tool Jacobian (projection)."""
        m = self.model
        return joint_term_torques(m.posture, m.joint_limits, m.robot, q, J)

    # ------------------------------------------------------------------ energy
    def rotational_potential(self, R):
        """V_rot = k k_rot (3 - tr(R R*^T)) / 2 = k k_rot ||R - R*||_F^2 / 4 (J), k the
        stiffness scale (:func:`~es_impedance.control.law.rotation_potential`).
        R (3, 3) -> float, (..., 3, 3) -> (...)."""
        V = rotation_potential(R, self.goal_rotation, self.stiffness_scale * self.rot_stiffness)
        return float(V) if V.ndim == 0 else V

    def joint_potential(self, q):
        """V_posture + V_limits (J) of the optional joint-space terms (0 when none are
        configured or the posture term is projected), q (..., nq) -> (...)."""
        m = self.model
        return joint_term_potential(m.posture, m.joint_limits, m.robot, q)

    @exclusive
    def potential_energy(self, q) -> float:
        """Controller potential k V_d(p - p*) + V_rot(R) [+ V_posture + V_limits] (J), k the
        stiffness scale, relative to the current goal."""
        q = self.robot.check_q(q)
        p, R = self.robot.forward_kinematics(q)
        return self.stiffness_scale * float(self.policy.potential(p - self.goal_position)) + self.rotational_potential(R) + float(
            self.joint_potential(q)
        )

    @exclusive
    def storage(self, q, qdot) -> float:
        """Storage function V = controller potential + 1/2 qdot^T M(q) qdot (J), relative to
        the current goal (``goal_position``, ``goal_rotation``) and stiffness scale."""
        q, qdot = self._check_state(q, qdot)
        M = self.robot.mass_matrix(q)
        with np.errstate(over="ignore", invalid="ignore"):
            V = self.potential_energy(q) + 0.5 * float(qdot @ M @ qdot)
        if not math.isfinite(V):
            raise NonFiniteOutputError(f"storage: the storage at this state is not finite ({V}): qdot "
                                       f"{qdot.tolist()} rad/s overflows its kinetic energy; refusing to return it")
        return V

    def total_energy(self, q, qdot) -> float:
        """H = storage(q, qdot) + tank energy (J): the storage function of the closed loop
        with the tank (without a tank: the storage)."""
        T = 0.0 if self.tank is None else self.tank.energy
        return self.storage(q, qdot) + T

    @exclusive
    def dissipation(self, q, qdot) -> float:
        """Power dissipated by the law: xdot^T D xdot + w^T D_rot w + qdot^T D_q qdot (W)."""
        q, qdot = self._check_state(q, qdot)
        with np.errstate(over="ignore", invalid="ignore"):
            P = float(self.dissipation_at(qdot, self.robot.jacobian(q) @ qdot))
        if not math.isfinite(P):
            raise NonFiniteOutputError(f"dissipation: the dissipated power at this state is not finite ({P}); "
                                       "refusing to return it")
        return P

    def dissipation_at(self, qdot, v6, v_ref=None):
        """The same power from joint velocities qdot (..., nq) and the tool twist
        v6 = J qdot (..., 6) = [xdot; w], batched over leading axes (W). With the goal's
        velocity v_ref = [xdot*; w*] (..., 6) the power the dampers take from the arm,
        xdot^T D(e_v) e_v + w^T D_rot e_w + qdot^T D_q qdot, e = v6 - v_ref."""
        xd, w = v6[..., :3], v6[..., 3:]
        ev, ew = (xd, w) if v_ref is None else (xd - v_ref[..., :3], w - v_ref[..., 3:])
        D = self.policy.damping(ev)
        return (np.einsum("...i,...ij,...j->...", xd, D, ev) + np.einsum("...i,ij,...j->...", w, self.rot_damping, ew)
                + np.sum(self.joint_damping * qdot * qdot, axis=-1))

    def passivity_facts(self) -> dict:
        """Which configured terms keep the passivity inequality (see
        :mod:`es_impedance.control.terms`)."""
        return {
            "gravity_compensation": self.gravity_compensation,
            "joint_damping_positive": bool(np.all(self.joint_damping > 0)),
            "posture": None if self.posture is None else (not self.posture.projected),
            "joint_limits": None if self.joint_limits is None else True,
            "torque_limits": None if self.torque_limits is None else "only while no joint saturates",
        }

    # ------------------------------------------------------------------ the names of the old layout
    # (private attributes the tests and older callers use; new code uses the public names)
    _torque = torque_f64
    _update = update_f64
    _check_goal = check_goal

    def _uses_kernel(self) -> bool:
        return self.model.uses_kernel

    _moves_gradually = moves_gradually
    _v_ref = property(lambda self: self.state.v_ref)
    _aux = property(lambda self: self.state.aux)
    _goal_settled = _state_value("goal_settled", "goal == target")
    _rot_moving = _state_value("rot_moving", "the goal rotation still moves")

    def _step_reference(self, q, qdot, v_ref) -> np.ndarray:
        st = self.state
        return law_step_reference(self.model, st, self.workspace, q, qdot, v_ref, st.aux)

    def _update_reference(self, q, qdot, dt) -> np.ndarray:
        return motion_step_reference(self.model, self.state, self.workspace, q, qdot, dt)

    def _motion_state(self) -> dict:
        st = self.state
        return {"goal": (st.goal_position.copy(), st.goal_rotation.copy()),
                "target": (st.target_position.copy(), st.target_rotation.copy()),
                "ms": st.motion.copy(), "v_ref": st.v_ref.copy(),
                "tank": None if st.tank is None else st.tank_array.copy()}

    def _restore_motion_state(self, saved: dict) -> None:
        st = self.state
        st.goal_position, st.goal_rotation = (a.copy() for a in saved["goal"])
        st.target_position, st.target_rotation = (a.copy() for a in saved["target"])
        st.motion[:] = saved["ms"]
        st.v_ref[:] = saved["v_ref"]
        if st.tank is not None and saved["tank"] is not None:
            st.tank_array[:] = saved["tank"]
