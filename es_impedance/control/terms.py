"""Terms of the Cartesian law beyond the core: the optional joint-space terms and the
record of one evaluation (:class:`ControlTerms`).

With the core law of :mod:`es_impedance.control.law` the controller
(:class:`~es_impedance.control.controller.CartesianESController`) computes

    tau = g(q) + J_p^T u + J_w^T m_rot - D_q qdot  [+ tau_posture(q)] [+ tau_limits(q)]   then [saturation]

Optional terms and the passivity inequality:

* posture (:class:`PostureTerm`, unprojected): tau = -K_n (q - q_ref), a joint-space
  potential added to V: KEEPS the inequality. With ``projected=True`` the torque is
  projected into the Jacobian null space (N^T tau, N = I - J^+ J): no longer the gradient
  of any potential, so it BREAKS the inequality in general (``verify`` reports it).
* joint limits (:class:`JointLimitTerm`): a one-sided quadratic potential in the last
  ``margin`` rad before each limit, added to V: KEEPS the inequality.
* torque limits: clipping tau to the actuator range changes the torque whenever it is
  active, so the inequality is only guaranteed while no joint saturates; ``terms()``
  reports saturation and the verifier counts it.

The ``check_*`` functions validate a controller's settings of these terms for a robot
(they raise InvalidInputError naming the argument); :func:`joint_term_torques` and
:func:`joint_term_potential` evaluate the posture and joint-limit terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import nonneg_vector as _nonneg_vector, positive_float as _positive_scalar
from ..exceptions import InvalidInputError
from .spec import DEFAULTS

__all__ = ["PostureTerm", "JointLimitTerm", "ControlTerms", "limit_excess", "check_posture", "check_joint_limits",
           "check_torque_limits", "joint_term_torques", "joint_term_potential"]


@dataclass(frozen=True)
class PostureTerm:
    """Joint-space posture spring tau = -K_n (q - q_ref), V = 1/2 (q - q_ref)^T K_n (q - q_ref).

    stiffness: N m/rad, scalar or (nq,), >= 0. q_ref: rad (default: the robot's home).
    projected: project into the task null space (breaks passivity, see module doc).
    """

    stiffness: float | np.ndarray = DEFAULTS.posture_stiffness
    q_ref: np.ndarray | None = None
    projected: bool = False


@dataclass(frozen=True)
class JointLimitTerm:
    """Repulsive potential V = 1/2 k sum(max(0, lower + margin - q)^2 + max(0, q - upper + margin)^2).

    margin: rad (> 0); stiffness: N m/rad (> 0).
    """

    margin: float = DEFAULTS.joint_limit_margin
    stiffness: float = DEFAULTS.joint_limit_stiffness


@dataclass(frozen=True)
class ControlTerms:
    """Every term of one controller evaluation (SI units)."""

    tau: np.ndarray  # final joint torque (N m), after saturation
    tau_unsaturated: np.ndarray
    gravity: np.ndarray
    translational: np.ndarray  # J_p^T u
    rotational: np.ndarray  # J_w^T m_rot
    joint_damping: np.ndarray  # -D_q qdot
    posture: np.ndarray
    joint_limits: np.ndarray
    x: np.ndarray  # p - p* (m)
    xdot: np.ndarray  # J_p qdot (m/s)
    w: np.ndarray  # J_w qdot (rad/s)
    u: np.ndarray  # ES force (N)
    m_rot: np.ndarray  # rotational moment (N m)
    saturated: np.ndarray  # bool per joint


def limit_excess(q, lower, upper, margin: float):
    """(below, above) >= 0 (rad): how far q (..., nq) is inside the ``margin`` before each
    lower / upper joint limit. The joint-limit term is tau = k (below - above),
    V = 1/2 k sum(below^2 + above^2) (one formula for the torque, the potential and
    verify)."""
    return np.maximum(0.0, lower + margin - q), np.maximum(0.0, q - (upper - margin))


def check_posture(posture, robot):
    """Validated :class:`PostureTerm` (stiffness (nq,), q_ref (nq,), default the robot's
    home) for ``robot``, or None."""
    if posture is None:
        return None
    if not isinstance(posture, PostureTerm):
        raise InvalidInputError(f"posture: expected a PostureTerm or None, got {type(posture).__name__}")
    k = _nonneg_vector(posture.stiffness, "posture.stiffness", robot.nq)
    q_ref = robot.q_home if posture.q_ref is None else robot.check_q(posture.q_ref, "posture.q_ref")
    return PostureTerm(k, np.array(q_ref, dtype=np.float64), bool(posture.projected))


def check_joint_limits(limits, robot):
    """Validated :class:`JointLimitTerm` for ``robot`` (margin below half of every joint's
    range), or None."""
    if limits is None:
        return None
    if not isinstance(limits, JointLimitTerm):
        raise InvalidInputError(f"joint_limits: expected a JointLimitTerm or None, got {type(limits).__name__}")
    margin = _positive_scalar(limits.margin, "joint_limits.margin")
    if np.any(2 * margin >= robot.upper - robot.lower):
        raise InvalidInputError(f"joint_limits.margin: {margin} rad is wider than half a joint's range")
    return JointLimitTerm(margin, _positive_scalar(limits.stiffness, "joint_limits.stiffness"))


def check_torque_limits(limits, robot):
    """(lower (nq,), upper (nq,)) torque limits (N m) from None, "robot" (the model's
    actuator range) or (lower, upper) arrays; None for none."""
    if limits is None:
        return None
    nq = robot.nq
    if isinstance(limits, str):
        if limits != "robot":
            raise InvalidInputError(f"torque_limits: expected None, 'robot' or (lower, upper), got {limits!r}")
        return np.array(robot.torque_lower), np.array(robot.torque_upper)
    try:
        lo, hi = (np.asarray(a, dtype=np.float64) for a in limits)
    except (TypeError, ValueError):
        raise InvalidInputError(f"torque_limits: expected (lower, upper) arrays, got {limits!r}") from None
    lo, hi = np.broadcast_to(lo, (nq,)).copy(), np.broadcast_to(hi, (nq,)).copy()
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or np.any(lo >= 0) or np.any(hi <= 0):
        raise InvalidInputError(f"torque_limits: expected finite lower < 0 < upper per joint, got {lo}, {hi}")
    return lo, hi


def joint_term_torques(posture, joint_limits, robot, q, J):
    """(posture, joint-limit) torques (nq,) at q of the validated terms (None: not
    configured); J the tool Jacobian (projection)."""
    nq = robot.nq
    tau_posture = np.zeros(nq)
    tau_limits = np.zeros(nq)
    if posture is not None:
        tau_posture = -posture.stiffness * (q - posture.q_ref)
        if posture.projected:
            N = np.eye(nq) - np.linalg.pinv(J) @ J
            tau_posture = N.T @ tau_posture
    if joint_limits is not None:
        below, above = limit_excess(q, robot.lower, robot.upper, joint_limits.margin)
        tau_limits = joint_limits.stiffness * (below - above)
    return tau_posture, tau_limits


def joint_term_potential(posture, joint_limits, robot, q):
    """V_posture + V_limits (J) of the validated terms (0 when none are configured or the
    posture term is projected), q (..., nq) -> (...)."""
    q = np.asarray(q, dtype=np.float64)
    V = np.zeros(q.shape[:-1])
    if posture is not None and not posture.projected:
        e = q - posture.q_ref
        V = V + 0.5 * np.sum(posture.stiffness * e * e, axis=-1)
    if joint_limits is not None:
        below, above = limit_excess(q, robot.lower, robot.upper, joint_limits.margin)
        V = V + 0.5 * joint_limits.stiffness * np.sum(below**2 + above**2, axis=-1)
    return V
