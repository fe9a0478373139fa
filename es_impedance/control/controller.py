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
stiffness paid from an energy tank: :mod:`es_impedance.control.goal_motion`. The law's functions
and the terms' types are re-exported here (``from es_impedance.control.controller import ...``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin

from . import law_kernel as _law_kernels
from .exclusive import exclusive, new_guard
from .._validation import (
    is_numeric as _numeric,
    positive_float as _positive_scalar,
    positive_vector as _positive_vector,
    real_array as _real_array,
    spd_matrix as _spd_matrix,
)
from .law import Kinematics, default_rot_damping, law_torque, rotation_error, tool_kinematics
from .terms import (
    ControlTerms,
    JointLimitTerm,
    PostureTerm,
    check_joint_limits,
    check_posture,
    check_torque_limits,
    joint_term_potential,
    joint_term_torques,
    limit_excess,
)
from ..exceptions import InvalidInputError, NonFiniteOutputError
from ..policy.es_policy import ESPolicy
from .goal_step_kernel import M_ROT_MOVING, M_SETTLED, check_goal
from .goal_motion import GoalMotion
from .spec import DEFAULTS
from .tank import EnergyTank

_F64 = np.dtype(np.float64)

__all__ = [
    "CartesianESController", "PostureTerm", "JointLimitTerm", "ControlTerms", "Kinematics", "tool_kinematics",
    "rotation_error", "law_torque", "limit_excess", "default_rot_damping",
]


class CartesianESController(GoalMotion):
    """Cartesian ES impedance controller for a fixed-base arm.

    Args:
        robot: a :class:`~es_impedance.robots.RobotModel` (``es.load_robot(name)``).
        policy: translational ESPolicy with dim 3.
        rot_stiffness: k_rot (N m/rad), > 0. The authors held rotation with K_rot = 4 I.
        rot_damping: D_rot (N m s/rad), scalar > 0 or SPD (3, 3); default
            sqrt(lambda_max(Lambda_rot) k_rot) with Lambda_rot the rotational block of the
            Cartesian inertia at home (the authors' max(sqrt(M_rot K_rot))).
        joint_damping: D_q (N m s/rad), scalar or (nq,), > 0.
        posture, joint_limits: optional terms (see :mod:`es_impedance.control.terms`).
        torque_limits: None, "robot" (the model's actuator range) or (lower, upper) arrays.
        goal: (position (3,), rotation (3, 3)); default the tool pose at home.
        gravity_compensation: add g(q) (keep True on a real arm).
        tank: an :class:`~es_impedance.EnergyTank` (or its JSON form {"capacity", "initial",
            "fill_fraction"}, e.g. in ControllerSpec options): :meth:`set_goal` and
            :meth:`set_stiffness_scale` then set targets that :meth:`update` approaches
            as far as the tank pays (passive, see :mod:`es_impedance.control.tank`). None: goal and
            stiffness changes apply at once, outside the guarantee.
        max_goal_speed: m/s (> 0, may be inf): how fast the goal moves towards its target
            in :meth:`update` (default 0.25 m/s with a tank; without a tank and without
            this argument set_goal jumps).
        max_goal_angular_speed: rad/s (> 0, may be inf), the same for the goal rotation
            (default 1.0 rad/s with a tank).
        feedforward: damp the velocity error to the moving goal, xdot - xdot*, w - w*,
            instead of xdot, w (trajectory tracking); with a tank its injected power is paid
            from the tank.

    Threads: the controller computes in one Pinocchio workspace, so one thread at a time
    may be inside it; a second thread entering while the first is inside raises
    :class:`~es_impedance.exceptions.ConcurrentUseError` (never a silently wrong torque).
    Use one controller (and one robot model, ``es.load_robot``) per thread.
    """

    def __init__(
        self,
        robot,
        policy: ESPolicy,
        *,
        rot_stiffness: float = DEFAULTS.rot_stiffness,
        rot_damping=None,
        joint_damping=DEFAULTS.joint_damping,
        posture: PostureTerm | None = None,
        joint_limits: JointLimitTerm | None = None,
        torque_limits=None,
        goal=None,
        gravity_compensation: bool = DEFAULTS.gravity_compensation,
        tank: EnergyTank | None = None,
        max_goal_speed: float | None = None,
        max_goal_angular_speed: float | None = None,
        feedforward: bool = False,
    ) -> None:
        self.robot = robot
        self.nq = robot.nq
        if self.nq < 3:
            raise InvalidInputError(f"robot: expected an arm with at least 3 joints (a tool position has 3 "
                                    f"coordinates), got {robot.name!r} with {self.nq}")
        if getattr(policy, "dim", None) != 3:
            raise InvalidInputError(
                f"policy: expected a translational policy with dim 3, got dim {getattr(policy, 'dim', None)!r}"
            )
        self.policy = policy
        self.rot_stiffness = _positive_scalar(rot_stiffness, "rot_stiffness")
        self.joint_damping = _positive_vector(joint_damping, "joint_damping", self.nq)
        self.gravity_compensation = bool(gravity_compensation)
        self._model = robot.pin_model
        self._data = robot.pin_model.createData()
        self._use_lock = new_guard()  # one thread at a time in _data (see es_impedance.control.exclusive)
        # a sane state: no joint more than pi rad beyond a limit (1e300 rad is not a pose)
        self._q_lo = np.asarray(robot.lower, dtype=np.float64) - math.pi
        self._q_hi = np.asarray(robot.upper, dtype=np.float64) + math.pi
        self._fid = robot.tool_frame_id
        self._lwa = pin.LOCAL_WORLD_ALIGNED
        self._zeros = np.zeros(self.nq)
        self._check_task_directions(posture)
        if rot_damping is None:
            rot_damping = default_rot_damping(robot, self.rot_stiffness)
        self.rot_damping = _spd_matrix(rot_damping, "rot_damping")
        self.posture = check_posture(posture, robot)
        self.joint_limits = check_joint_limits(joint_limits, robot)
        self.torque_limits = check_torque_limits(torque_limits, robot)
        self._reach = self._reach_radius()
        pin.forwardKinematics(self._model, self._data, robot.q_home)
        self._shoulder = self._data.oMi[2].translation.copy()  # joint 2 origin (m), for the reach check
        self._init_motion(tank, max_goal_speed, max_goal_angular_speed, feedforward)
        if goal is None:
            p, R = robot.forward_kinematics(robot.q_home)
            goal = (p, R)
        self._set_goal_now(*self._check_goal(*goal))

    # ------------------------------------------------------------------ configuration
    def _check_task_directions(self, posture) -> None:
        """Any nq >= 3: ``uncontrollable`` holds the (k, 6) tool twists [v; w] no joint
        velocity produces at home (nq < 6: k >= 6 - nq; a UserWarning names them: along
        them the translational policy and the rotational spring cannot both be satisfied,
        the arm settles where J^T [f; m_rot] = 0); ``null_space_dim`` = nq - rank J(q_home)
        (0 for nq = 6: a projected posture term has nothing to act on and is refused)."""
        self.uncontrollable = self.robot.uncontrollable_directions()
        self.null_space_dim = self.nq - (6 - len(self.uncontrollable))
        if len(self.uncontrollable):
            words = "; ".join(self.robot.describe_twist(d) for d in self.uncontrollable)
            warnings.warn(
                f"{self.robot.name} ({self.nq} joints): at q_home the tool cannot move in "
                f"{len(self.uncontrollable)} Cartesian direction(s): {words}. The controller cannot control "
                "them; the goal pose is reached only where it is consistent with them",
                UserWarning, stacklevel=3)
        if posture is not None and getattr(posture, "projected", False) and self.null_space_dim == 0:
            raise InvalidInputError(
                f"posture: projected=True acts in the Jacobian null space, but {self.robot.name} has "
                f"{self.nq} joints and no null space at home (nq - rank J = 0); use projected=False")

    def _reach_radius(self) -> float:
        """Upper bound on the distance from the shoulder (joint 2 origin) to the tool:
        the sum of the link offsets after joint 2 plus the stroke of prismatic joints (m)."""
        m = self._model
        total = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(3, m.njoints))
        for j in range(2, m.njoints):
            if m.joints[j].shortname().startswith(("JointModelP", "JointModelPrismatic")):
                i = m.joints[j].idx_q
                total += float(max(abs(m.lowerPositionLimit[i]), abs(m.upperPositionLimit[i])))
        f = m.frames[self._fid]
        total += float(np.linalg.norm(f.placement.translation))
        return total

    def _check_goal(self, position, rotation=None):
        """Validated (p (3,), R (3, 3)) of a goal pose; rotation None: the current target's."""
        p = np.asarray(position, dtype=np.float64) if _numeric(position) else None
        if p is None or p.shape != (3,) or not np.isfinite(p).all():
            raise InvalidInputError(f"position: expected a finite goal position of shape (3,) in m, got {position!r}")
        if rotation is None:
            if not hasattr(self, "target_rotation"):
                raise InvalidInputError("rotation: expected a goal rotation matrix (3, 3) for the first goal")
            R = self.target_rotation
        else:
            R = np.asarray(rotation, dtype=np.float64) if _numeric(rotation) else None
            if (R is None or R.shape != (3, 3) or not np.isfinite(R).all()
                    or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0):
                raise InvalidInputError(f"rotation: expected a rotation matrix (3, 3), orthonormal with det +1, got {rotation!r}")
        d = p - self._shoulder
        dist = math.sqrt(float(d @ d))
        if dist > self._reach:
            raise InvalidInputError(
                f"position: goal {p.tolist()} m is {dist:.3f} m from the shoulder, beyond the arm's "
                f"reach of {self._reach:.3f} m"
            )
        return p.copy(), R.copy()

    @exclusive
    def set_goal(self, position, rotation=None) -> None:
        """Set the goal pose p* (m, world frame) and R* (rotation matrix; default: keep the
        current target orientation). Raises InvalidInputError if malformed or out of reach.

        With a tank (or goal speed limits) this sets the TARGET: :meth:`update` moves the
        goal the law uses (``goal_position``, ``goal_rotation``) towards it, no faster than
        the speed limits and, with a tank, only as far as the tank pays. Without either
        the goal jumps at once (not covered by the passivity guarantee)."""
        if type(position) is np.ndarray and position.shape == (3,) and position.dtype is _F64 and (
                rotation is None or (type(rotation) is np.ndarray and rotation.shape == (3, 3) and rotation.dtype is _F64)):
            # fast path for goals streamed at the control rate (float64 arrays): one compiled check
            R = self.target_rotation if rotation is None else rotation
            same = check_goal(position, R, self.goal_rotation, self._shoulder, self._reach)
            if same >= 0:
                p = position.copy()
                if rotation is not None:
                    R = R.copy()
                if self._moves_gradually:
                    ms = self._ms
                    if same == 1:
                        ms[M_ROT_MOVING] = 1.0
                    self.target_position, self.target_rotation = p, R
                    ms[M_SETTLED] = 0.0
                else:
                    self._set_goal_now(p, R)
                return
        p, R = self._check_goal(position, rotation)  # converts, or names what is wrong
        if self._moves_gradually:
            self._rot_moving = self._rot_moving or not np.array_equal(R, self.goal_rotation)
            self.target_position, self.target_rotation = p, R
            self._goal_settled = False
        else:
            self._set_goal_now(p, R)

    def _set_goal_now(self, p, R) -> None:
        self.goal_position = p.copy()
        self.goal_rotation = R.copy()
        self.target_position = p.copy()
        self.target_rotation = R.copy()
        self._goal_settled = True
        self._rot_moving = False

    # ------------------------------------------------------------------ control law
    @exclusive
    def kinematics(self, q, qdot) -> Kinematics:
        """:class:`Kinematics` of the tool frame at q, qdot (nq,) or (..., nq) (rad, rad/s);
        g is zero when gravity compensation is off."""
        q = _real_array(q, "q") if _numeric(q) else q
        qdot = _real_array(qdot, "qdot") if _numeric(qdot) else qdot
        if not isinstance(q, np.ndarray) or not isinstance(qdot, np.ndarray) or q.ndim == 1:
            q, qdot = self._check_state(q, qdot)
        elif (q.shape[-1] != self.nq or q.shape != qdot.shape or not (np.isfinite(q).all() and np.isfinite(qdot).all())):
            raise InvalidInputError(
                f"q, qdot: expected finite arrays of the same shape (..., {self.nq}), got {q.shape} and {qdot.shape}"
            )
        return tool_kinematics(self._model, self._data, self._fid, q, qdot, self.gravity_compensation)

    def _check_state(self, q, qdot):
        """(q, qdot) as finite float64 arrays (nq,), q within pi rad of the joint limits.
        Real numbers only: complex, boolean, string and object arrays are refused naming
        the argument (numpy would drop an imaginary part or parse "1.5" silently)."""
        qa = q if type(q) is np.ndarray and q.dtype is _F64 else _real_array(q, "q")
        va = qdot if type(qdot) is np.ndarray and qdot.dtype is _F64 else _real_array(qdot, "qdot")
        if qa.shape != (self.nq,) or va.shape != (self.nq,) or not (np.isfinite(qa).all() and np.isfinite(va).all()):
            qa = self.robot.check_q(q, "q")
            va = self.robot.check_q(qdot, "qdot")
        if not ((qa >= self._q_lo).all() and (qa <= self._q_hi).all()):
            i = int(np.argmax(np.maximum(self._q_lo - qa, qa - self._q_hi)))
            raise InvalidInputError(
                f"q: joint {self.robot.joint_names[i]} at {qa[i]:.6g} rad is more than pi rad outside its limits "
                f"[{self.robot.lower[i]:.4f}, {self.robot.upper[i]:.4f}] rad: not a state of this arm (units? deg?)"
            )
        return qa, va

    @exclusive
    def torque(self, q, qdot) -> np.ndarray:
        """Joint torque tau (nq,) in N m at joint positions q (rad) and velocities qdot (rad/s)."""
        q, qdot = self._check_state(q, qdot)
        return self._torque(q, qdot)

    def _uses_kernel(self) -> bool:
        pol = self.policy
        return type(pol) is ESPolicy and pol.uses_kernel

    @exclusive
    def _torque(self, q, qdot, v_ref=None) -> np.ndarray:
        """:meth:`torque` for q, qdot already float64 arrays of shape (nq,) (callers that
        produce the state themselves, e.g. the admittance virtual arm), with velocity
        feed-forward v_ref = [xdot*; w*] (6,) (None: none). Leaves the energy bookkeeping
        of the state in self._aux (see _law_kernels.cartesian_step). Non-finite input still
        raises: the compiled kernel checks it (codes 1, 2)."""
        if not self._uses_kernel():
            return self._step_reference(q, qdot, self._no_ff if v_ref is None else v_ref)
        return self._law_at(q, qdot, self._frame(q), self._no_ff if v_ref is None else v_ref)

    def _frame(self, q):
        """(J, oMf) of the tool frame at q (one Pinocchio pass), for _law_at."""
        J = pin.computeFrameJacobian(self._model, self._data, q, self._fid, self._lwa)
        return J, pin.updateFramePlacement(self._model, self._data, self._fid)

    def _law_at(self, q, qdot, frame, v_ref) -> np.ndarray:
        """The compiled law at q, qdot with the tool frame (J, oMf) already computed."""
        J, oMf = frame
        pol = self.policy
        g = pin.computeGeneralizedGravity(self._model, self._data, q) if self.gravity_compensation else self._zeros
        tau = np.empty(self.nq)
        c = pol._require_centred()
        code = _law_kernels.cartesian_step(
            pol._theta, pol._ints, pol._floats, c.offset, c.value, J, oMf.translation, oMf.rotation, qdot, g,
            self.goal_position, self.goal_rotation, self.rot_damping, self.rot_stiffness, self.joint_damping,
            self.stiffness_scale, v_ref, tau, self._aux,
        )
        return self._finish_torque(code, q, J, tau)

    def _finish_torque(self, code: int, q, J, tau) -> np.ndarray:
        """A compiled law's torque: refused when the kernel reported a non-finite result
        (``code`` != 0), else plus the posture and joint-limit terms, within the torque limits."""
        if code:
            raise NonFiniteOutputError(
                "torque: the controller produced a non-finite torque (overflow in the policy "
                "or the state); refusing to return it"
            )
        if self.posture is not None or self.joint_limits is not None:
            posture, limits = self._extra_terms(q, J)
            tau += posture + limits
        if self.torque_limits is not None:
            tau = np.clip(tau, *self.torque_limits)
        return tau

    def _step_reference(self, q, qdot, v_ref) -> np.ndarray:
        """numpy twin of the compiled step (:func:`es_impedance.control.law_kernel.cartesian_step`):
        torque with stiffness scale and feed-forward, energy bookkeeping into self._aux."""
        kin = self.kinematics(q, qdot)
        pol = self.policy
        x = kin.p - self.goal_position
        ev, ew = kin.xdot - v_ref[:3], kin.w - v_ref[3:]
        Dv = np.asarray(pol.damping(ev), dtype=np.float64) @ ev  # for the bookkeeping
        u = np.asarray(pol.action(x, ev), dtype=np.float64)  # the policy's own action (any policy object)
        ks = self.stiffness_scale
        if ks != 1.0:
            u = u - (ks - 1.0) * np.asarray(pol.potential_grad(x), dtype=np.float64)
        law, _ = law_torque(kin, qdot, u, self.goal_rotation, ks * self.rot_stiffness, self.rot_damping,
                            self.joint_damping, w_ref=v_ref[3:])
        posture, limits = self._extra_terms(q, kin.J)
        tau = law + posture + limits
        if not np.isfinite(tau).all():
            raise NonFiniteOutputError("torque: the controller produced a non-finite torque; refusing to return it")
        if self.torque_limits is not None:
            tau = np.clip(tau, *self.torque_limits)
        Dw = self.rot_damping @ ew
        E = kin.R - self.goal_rotation
        self._aux[:] = (float(pol.potential(x)), float(ev @ Dv + ew @ Dw + np.sum(self.joint_damping * qdot * qdot)),
                        -float(v_ref[:3] @ Dv + v_ref[3:] @ Dw), 0.25 * float(np.sum(E * E)))
        return tau

    def torque_reference(self, q, qdot) -> np.ndarray:
        """numpy implementation of :meth:`torque` (the reference for the compiled path):
        the policy's action and :func:`law_torque` (as :meth:`terms`)."""
        return self.terms(q, qdot).tau

    def _extra_terms(self, q, J):
        """(posture, joint-limit) torques (nq,) at q; J the tool Jacobian (projection)."""
        return joint_term_torques(self.posture, self.joint_limits, self.robot, q, J)

    @exclusive
    def terms(self, q, qdot) -> ControlTerms:
        """All terms of the law at (q, qdot), for analysis and verification."""
        q, qdot = self._check_state(q, qdot)
        kin = self.kinematics(q, qdot)
        x = kin.p - self.goal_position
        u = np.asarray(self.policy.action(x, kin.xdot), dtype=np.float64)
        ks = self.stiffness_scale
        if ks != 1.0:
            u = u - (ks - 1.0) * np.asarray(self.policy.potential_grad(x), dtype=np.float64)
        law, m_rot = law_torque(kin, qdot, u, self.goal_rotation, ks * self.rot_stiffness, self.rot_damping,
                                self.joint_damping)
        J = kin.J
        posture, limits = self._extra_terms(q, J)
        trans, rot, damp = J[:3].T @ u, J[3:].T @ m_rot, -self.joint_damping * qdot
        raw = law + posture + limits
        if not np.isfinite(raw).all():
            raise NonFiniteOutputError("torque: the controller produced a non-finite torque; refusing to return it")
        tau = raw if self.torque_limits is None else np.clip(raw, *self.torque_limits)
        sat = np.zeros(self.nq, dtype=bool) if self.torque_limits is None else (tau != raw)
        return ControlTerms(tau, raw, np.array(kin.g), trans, rot, damp, posture, limits, x, kin.xdot, kin.w, u,
                            m_rot, sat)

    # ------------------------------------------------------------------ energy
    def rotational_potential(self, R):
        """V_rot = k k_rot (3 - tr(R R*^T)) / 2 = k k_rot ||R - R*||_F^2 / 4 (J), k the
        stiffness scale; the second form is exactly >= 0 and accurate near the goal.
        R (3, 3) -> float, (..., 3, 3) -> (...)."""
        E = np.asarray(R, dtype=np.float64) - self.goal_rotation
        V = 0.25 * self.stiffness_scale * self.rot_stiffness * np.sum(E * E, axis=(-2, -1))
        return float(V) if V.ndim == 0 else V

    def joint_potential(self, q):
        """V_posture + V_limits (J) of the optional joint-space terms (0 when none are
        configured or the posture term is projected), q (..., nq) -> (...)."""
        return joint_term_potential(self.posture, self.joint_limits, self.robot, q)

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

    def dissipation_at(self, qdot, v6):
        """The same power from joint velocities qdot (..., nq) and the tool twist
        v6 = J qdot (..., 6) = [xdot; w], batched over leading axes (W)."""
        xd, w = v6[..., :3], v6[..., 3:]
        D = self.policy.damping(xd)
        return (np.einsum("...i,...ij,...j->...", xd, D, xd) + np.einsum("...i,ij,...j->...", w, self.rot_damping, w)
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
