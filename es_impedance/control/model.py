"""The Cartesian ES controller as data, Pinocchio-style: what it is (this module) and what
it knows now (:mod:`es_impedance.control.state`).

* :class:`ControllerModel` (immutable): the robot, the policy, the gains (k_rot, D_rot,
  D_q), the optional terms, the torque and goal speed limits, and the facts the
  controller derives from the robot once (uncontrollable tool directions, null-space
  dimension, reach). Built and validated by :meth:`ControllerModel.build`, or with its
  initial state from a :class:`~es_impedance.control.spec.ControllerSpec`
  (``spec.build_model(policy) -> (model, state)``).
* :class:`~es_impedance.control.state.ControllerState` (copyable): the goal the law uses
  and the target it moves to, the stiffness scale and its target, the motion flags and
  the last update's record, the goal velocity fed forward, the energy bookkeeping of the
  last law evaluation, and the :class:`~es_impedance.control.tank.EnergyTank` that pays
  goal motion (its level).
* :class:`Workspace`: the Pinocchio ``Data`` and scratch arrays one thread computes in.

The functions over them: :mod:`es_impedance.control.step` (``torque(model, state, q,
qdot)``, ``terms_at``) and :mod:`es_impedance.control.goal_motion` (``update(model, state,
q, qdot, dt) -> (tau, state)``, ``set_goal``, ``set_stiffness_scale``);
:class:`~es_impedance.control.controller.CartesianESController` is the object over one
model and one state. The validation helpers :func:`check_state`, :func:`check_goal` and
:func:`check_period` name the argument that is wrong (InvalidInputError).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import warnings
import weakref
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .._validation import (
    is_numeric,
    is_real_number,
    positive_float,
    positive_vector,
    real_array,
    spd_matrix,
)
from ..exceptions import InvalidInputError
from ..policy.es_policy import ESPolicy
from ..robots.inertia import user_stacklevel
from .sampled_data import (SampledDataMargin, check_sampled_data, default_joint_damping, default_rot_damping_at_rate,
                           sampled_data_margin)
from .spec import DEFAULTS
from .tank import EnergyTank
from .terms import JointLimitTerm, PostureTerm, check_joint_limits, check_posture, check_torque_limits

__all__ = ["ControllerModel", "Workspace", "check_state", "check_goal", "check_period", "as_tank", "reach_radius",
           "LWA"]

#: Pinocchio's frame convention for the tool Jacobian (LOCAL_WORLD_ALIGNED)
LWA = pin.LOCAL_WORLD_ALIGNED
_F64 = np.dtype(np.float64)


class Workspace:
    """Where one thread computes a model's law: Pinocchio ``data`` of the robot's model
    and scratch arrays (``zeros`` (nq,), ``no_ff`` (6,) the zero feed-forward, ``aux`` (4,)
    the energy bookkeeping of evaluations whose state is not to be written)."""

    __slots__ = ("pin_model", "data", "zeros", "no_ff", "aux")

    def __init__(self, model: "ControllerModel") -> None:
        self.pin_model = model.robot.pin_model
        self.data = self.pin_model.createData()
        self.zeros = np.zeros(model.nq)
        self.no_ff = np.zeros(6)
        self.aux = np.zeros(4)


@dataclass(frozen=True, eq=False)
class ControllerModel:
    """What the controller is (immutable; build it with :meth:`build` or ``ControllerSpec.build_model``).

    robot: a :class:`~es_impedance.robots.RobotModel`; policy: translational ESPolicy (dim 3);
    rot_stiffness: k_rot (N m/rad); rot_damping: D_rot (3, 3) SPD (N m s/rad);
    joint_damping: D_q (nq,) (N m s/rad); gravity_compensation: add g(q); rate: the
    control rate (Hz) the gains were checked for, sampled_data: that check's
    :class:`~es_impedance.control.sampled_data.SampledDataMargin`;
    posture, joint_limits: validated optional terms or None; torque_limits: (lower, upper)
    (nq,) each (N m) or None; max_goal_speed (m/s), max_goal_angular_speed (rad/s): how
    fast ``update`` moves the goal to its target (inf: no limit); max_stiffness_rate (1/s):
    how fast ``update`` moves the stiffness scale to its target (inf: no limit); feedforward:
    damp xdot - xdot*, w - w* (tracking); moves_gradually: ``set_goal`` and
    ``set_stiffness_scale`` set targets that ``update`` approaches (a tank, or a finite
    limit: the default) instead of applying at once.
    Derived from the robot: nq, tool_frame_id, uncontrollable ((k, 6) tool twists no joint
    velocity produces at home), null_space_dim (nq - rank J(q_home)), shoulder (joint 2
    origin at home, m) and reach (m) for the goal check, q_lower / q_upper (the joint
    limits -+ pi rad: the states :func:`check_state` accepts).

    Changing a setting gives a new model (:meth:`replace`, no validation: the caller's
    responsibility, as for attribute assignment on the controller object).
    """

    robot: object
    policy: object
    rot_stiffness: float
    rot_damping: np.ndarray
    joint_damping: np.ndarray
    gravity_compensation: bool
    posture: PostureTerm | None
    joint_limits: JointLimitTerm | None
    torque_limits: tuple | None
    max_goal_speed: float
    max_goal_angular_speed: float
    feedforward: bool
    moves_gradually: bool
    nq: int
    tool_frame_id: int
    uncontrollable: np.ndarray
    null_space_dim: int
    shoulder: np.ndarray
    reach: float
    q_lower: np.ndarray
    q_upper: np.ndarray
    rate: float = DEFAULTS.rate
    sampled_data: SampledDataMargin | None = None
    max_stiffness_rate: float = math.inf
    _threads: threading.local = field(default_factory=threading.local, init=False, repr=False)

    @classmethod
    def build(cls, robot, policy, *, rot_stiffness: float = DEFAULTS.rot_stiffness, rot_damping=None,
              joint_damping=None, posture: PostureTerm | None = None,
              joint_limits: JointLimitTerm | None = None, torque_limits=None,
              gravity_compensation: bool = DEFAULTS.gravity_compensation, max_goal_speed: float | None = None,
              max_goal_angular_speed: float | None = None, max_stiffness_rate: float | None = None,
              feedforward: bool = False, with_tank: bool = False,
              rate: float | None = None, strict: bool = True, stacklevel: int = 1) -> "ControllerModel":
        """The validated model (arguments as :class:`~es_impedance.control.controller.CartesianESController`'s;
        ``with_tank``: the controller has an energy tank; the goal speed limits default to
        :data:`~es_impedance.control.spec.DEFAULTS` ``max_goal_speed`` and
        ``max_goal_angular_speed`` with or without one, and the goal moves gradually unless
        both are inf and there is no tank). Raises InvalidInputError naming the argument; warns
        (UserWarning; ``stacklevel`` 1 names the caller of build, 2 its caller, ...) when
        the tool cannot move in some directions at home (nq < 6).

        Gains and rate (:mod:`es_impedance.control.sampled_data`): ``rot_damping`` None and
        ``joint_damping`` None are derived from the arm's inertia at home and ``rate``
        (Hz, default DEFAULTS.rate): the nominal defaults, reduced only where they would
        take more than a quarter of the sampled-data bound. The gains, with the policy's
        certified damping and stiffness bounds mapped through the Jacobian, must satisfy
        dt lambda_max(M^-1 C) + dt^2 / 2 lambda_max(M^-1 K) <= 1 at home: otherwise
        InvalidInputError naming the joint, its effective inertia, the damping, the rate
        and the fixes (``strict=False``: a SampledDataWarning instead)."""
        nq = robot.nq
        if nq < 3:
            raise InvalidInputError(f"robot: expected an arm with at least 3 joints (a tool position has 3 "
                                    f"coordinates), got {robot.name!r} with {nq}")
        if getattr(policy, "dim", None) != 3:
            raise InvalidInputError(
                f"policy: expected a translational policy with dim 3, got dim {getattr(policy, 'dim', None)!r}"
            )
        k_rot = positive_float(rot_stiffness, "rot_stiffness")
        rate = DEFAULTS.rate if rate is None else positive_float(rate, "rate", unit="Hz")
        if not math.isfinite(rate):
            raise InvalidInputError(f"rate: expected a finite control rate in Hz, got {rate!r}")
        if not isinstance(strict, bool):
            raise InvalidInputError(f"strict: expected True or False, got {strict!r}")
        if joint_damping is None:
            joint_damping = default_joint_damping(robot, rate, DEFAULTS.joint_damping)
        d_q = positive_vector(joint_damping, "joint_damping", nq)
        # a sane state: no joint more than pi rad beyond a limit (1e300 rad is not a pose)
        q_lower = np.asarray(robot.lower, dtype=np.float64) - math.pi
        q_upper = np.asarray(robot.upper, dtype=np.float64) + math.pi
        uncontrollable, null_dim = _task_directions(robot, posture, stacklevel + 2)
        if rot_damping is None:
            rot_damping = default_rot_damping_at_rate(robot, k_rot, rate)
        d_rot = spd_matrix(rot_damping, "rot_damping")
        posture = check_posture(posture, robot)
        joint_limits = check_joint_limits(joint_limits, robot)
        extra = np.zeros((nq, nq))
        if posture is not None:
            extra += np.diag(np.broadcast_to(np.asarray(posture.stiffness, dtype=np.float64), (nq,)))
        if joint_limits is not None:
            extra += float(joint_limits.stiffness) * np.eye(nq)
        margin = check_sampled_data(sampled_data_margin(robot, policy, rot_stiffness=k_rot, rot_damping=d_rot,
                                                        joint_damping=d_q, rate=rate, extra_stiffness=extra), strict)
        torque_limits = check_torque_limits(torque_limits, robot)
        reach = reach_radius(robot)
        pm = robot.pin_model
        data = pm.createData()
        pin.forwardKinematics(pm, data, robot.q_home)
        shoulder = data.oMi[2].translation.copy()  # joint 2 origin (m), for the reach check
        if not isinstance(feedforward, bool):
            raise InvalidInputError(f"feedforward: expected True or False, got {feedforward!r}")
        vmax = _speed(max_goal_speed, "max_goal_speed", DEFAULTS.max_goal_speed)
        wmax = _speed(max_goal_angular_speed, "max_goal_angular_speed", DEFAULTS.max_goal_angular_speed)
        smax = _speed(max_stiffness_rate, "max_stiffness_rate", DEFAULTS.max_stiffness_rate)
        moves = bool(with_tank) or math.isfinite(vmax) or math.isfinite(wmax) or math.isfinite(smax)
        return cls(robot, policy, k_rot, d_rot, d_q, bool(gravity_compensation), posture, joint_limits,
                   torque_limits, vmax, wmax, feedforward, moves, nq, int(robot.tool_frame_id), uncontrollable,
                   null_dim, shoulder, reach, q_lower, q_upper, rate, margin, smax)

    def replace(self, **changes) -> "ControllerModel":
        """A copy with ``changes`` (field=value; not validated)."""
        return dataclasses.replace(self, **changes)

    @property
    def uses_kernel(self) -> bool:
        """Whether the compiled law serves this model's policy (a built-in ESPolicy whose
        action is compiled); otherwise the numpy twins run."""
        pol = self.policy
        return type(pol) is ESPolicy and pol.uses_kernel

    def workspace(self) -> Workspace:
        """This thread's :class:`Workspace` for this model (made on first use)."""
        ws = getattr(self._threads, "ws", None)
        if ws is None:
            ws = self._threads.ws = Workspace(self)
        return ws


def _speed(value, name: str, default: float) -> float:
    """A rate limit: None -> ``default``; a real number > 0, or inf (no limit)."""
    if value is None:
        return default
    if is_real_number(value) and float(value) == math.inf:
        return math.inf
    return positive_float(value, name)


#: robots whose uncontrollable directions were already named (one warning per RobotModel)
_WARNED_DIRECTIONS: "weakref.WeakSet" = weakref.WeakSet()


def _task_directions(robot, posture, stacklevel: int):  # stacklevel kept for the callers' signature
    """(uncontrollable, null_space_dim) of ``robot`` at home: the (k, 6) tool twists
    [v; w] no joint velocity produces and nq - rank J(q_home) (0 for nq = 6: a projected
    posture term has nothing to act on and is refused). An arm with nq < 6 joints (k >= 6 - nq
    by its structure) gets one UserWarning per RobotModel, on the user's line, naming the
    directions (along them the translational policy and the rotational spring cannot both
    be satisfied: the arm settles where J^T [f; m_rot] = 0). A singular home of an arm with
    nq >= 6 is not repeated here: the loader named it once when it loaded the arm
    (:func:`es_impedance.robots.loader.warn_singular_home`)."""
    uncontrollable = robot.uncontrollable_directions()
    null_dim = robot.nq - (6 - len(uncontrollable))
    if len(uncontrollable) and robot.nq < 6 and robot not in _WARNED_DIRECTIONS:
        _WARNED_DIRECTIONS.add(robot)
        words = "; ".join(robot.describe_twist(d) for d in uncontrollable)
        warnings.warn(
            f"{robot.name} ({robot.nq} joints): at q_home the tool cannot move in "
            f"{len(uncontrollable)} Cartesian direction(s): {words}. The controller cannot control "
            "them; the goal pose is reached only where it is consistent with them",
            UserWarning, stacklevel=user_stacklevel())
    if posture is not None and getattr(posture, "projected", False) and null_dim == 0:
        raise InvalidInputError(
            f"posture: projected=True acts in the Jacobian null space, but {robot.name} has "
            f"{robot.nq} joints and no null space at home (nq - rank J = 0); use projected=False")
    return uncontrollable, null_dim


def reach_radius(robot) -> float:
    """Upper bound on the distance from the shoulder (joint 2 origin) to the tool: the sum
    of the link offsets after joint 2 plus the stroke of prismatic joints (m)."""
    m = robot.pin_model
    total = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(3, m.njoints))
    for j in range(2, m.njoints):
        if m.joints[j].shortname().startswith(("JointModelP", "JointModelPrismatic")):
            i = m.joints[j].idx_q
            total += float(max(abs(m.lowerPositionLimit[i]), abs(m.upperPositionLimit[i])))
    f = m.frames[robot.tool_frame_id]
    total += float(np.linalg.norm(f.placement.translation))
    return total


def as_tank(tank) -> EnergyTank | None:
    """An :class:`EnergyTank`, its JSON form {"capacity", "initial", "fill_fraction"} (e.g.
    in ControllerSpec options) made into one, or None; anything else is refused."""
    if isinstance(tank, dict):
        unknown = set(tank) - {"capacity", "initial", "fill_fraction"}
        if unknown or "capacity" not in tank:
            raise InvalidInputError(f"tank: expected a dict with 'capacity' (and optionally 'initial', "
                                    f"'fill_fraction'), got keys {sorted(tank)}")
        tank = EnergyTank(**tank)
    if tank is not None and not isinstance(tank, EnergyTank):
        raise InvalidInputError(f"tank: expected an EnergyTank, its dict or None, got {type(tank).__name__}")
    return tank


def check_state(model: ControllerModel, q, qdot):
    """(q, qdot) as finite float64 arrays (nq,), q within pi rad of the joint limits.
    Real numbers only: complex, boolean, string and object arrays are refused naming the
    argument (numpy would drop an imaginary part or parse "1.5" silently)."""
    nq = model.nq
    qa = q if type(q) is np.ndarray and q.dtype is _F64 else real_array(q, "q")
    va = qdot if type(qdot) is np.ndarray and qdot.dtype is _F64 else real_array(qdot, "qdot")
    if qa.shape != (nq,) or va.shape != (nq,) or not (np.isfinite(qa).all() and np.isfinite(va).all()):
        qa = model.robot.check_q(q, "q")
        va = model.robot.check_q(qdot, "qdot")
    lo, hi = model.q_lower, model.q_upper
    if not ((qa >= lo).all() and (qa <= hi).all()):
        robot = model.robot
        i = int(np.argmax(np.maximum(lo - qa, qa - hi)))
        raise InvalidInputError(
            f"q: joint {robot.joint_names[i]} at {qa[i]:.6g} rad is more than pi rad outside its limits "
            f"[{robot.lower[i]:.4f}, {robot.upper[i]:.4f}] rad: not a state of this arm (units? deg?)"
        )
    return qa, va


def check_goal(model: ControllerModel, position, rotation=None, current_rotation=None):
    """Validated copies (p (3,), R (3, 3)) of a goal pose within the arm's reach;
    rotation None: ``current_rotation`` (the current target's; required then)."""
    p = np.asarray(position, dtype=np.float64) if is_numeric(position) else None
    if p is None or p.shape != (3,) or not np.isfinite(p).all():
        raise InvalidInputError(f"position: expected a finite goal position of shape (3,) in m, got {position!r}")
    if rotation is None:
        if current_rotation is None:
            raise InvalidInputError("rotation: expected a goal rotation matrix (3, 3) for the first goal")
        R = current_rotation
    else:
        R = np.asarray(rotation, dtype=np.float64) if is_numeric(rotation) else None
        if (R is None or R.shape != (3, 3) or not np.isfinite(R).all()
                or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0):
            raise InvalidInputError(f"rotation: expected a rotation matrix (3, 3), orthonormal with det +1, got {rotation!r}")
    d = p - model.shoulder
    dist = math.sqrt(float(d @ d))
    if dist > model.reach:
        raise InvalidInputError(
            f"position: goal {p.tolist()} m is {dist:.3f} m from the shoulder, beyond the arm's "
            f"reach of {model.reach:.3f} m"
        )
    return p.copy(), R.copy()


def check_period(dt) -> float:
    """The control period dt (s) as a finite float > 0, else InvalidInputError."""
    if type(dt) is float and 0.0 < dt < math.inf:
        return dt
    dt = positive_float(dt, "dt", unit="s")
    if not math.isfinite(dt):
        raise InvalidInputError(f"dt: expected a finite control period > 0 in s, got {dt!r}")
    return dt
