"""The Cartesian energy-shaping law of an arm, as free functions (Jacobian transpose).

    tau = g(q) + J_p^T u(p - p*, J_p qdot) + J_w^T m_rot(R, w) - D_q qdot

* u is any :class:`~es_impedance.ESPolicy` of dim 3 (translation, N), x = p - p* in m.
* Rotation: the smooth trace potential V_rot = k_rot (3 - tr(R_e)) / 2 = k_rot (1 - cos theta)
  with R_e = R R*^T (world-frame error, theta its angle), and
  m_rot = -k_rot vee((R_e - R_e^T) / 2) - D_rot w   (N m).
  It is C^infinity in R (no quaternion hemisphere flip, so no torque discontinuity at
  theta = pi); the price is a second, unstable equilibrium at theta = pi, where the
  restoring torque k_rot sin(theta) vanishes. Convergence is therefore almost global
  (all initial orientations but a set of measure zero), and passivity is global.

:func:`tool_kinematics` gives the :class:`Kinematics` the law reads (Pinocchio),
:func:`rotation_error` the rotation error vector a(R), :func:`law_torque` the torque
(compiled, :mod:`es_impedance.control.law_kernel`), :func:`rotation_potential` V_rot,
:func:`default_rot_damping` the default D_rot. Each compiled function has its numpy twin
here, written from the formulas above and used by the tests and by the paths the kernel
does not serve: :func:`rotation_error_reference`, :func:`law_torque_reference`. The
controller that holds the goal, the optional terms and the energy bookkeeping is
:class:`~es_impedance.control.controller.CartesianESController`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from . import law_kernel as _law_kernels
from ..exceptions import NonFiniteOutputError

__all__ = ["Kinematics", "tool_kinematics", "rotation_error", "rotation_error_reference", "rotation_potential",
           "law_torque", "law_torque_reference", "cartesian_inertia_at", "default_rot_damping"]


class Kinematics(NamedTuple):
    """Tool kinematics and gravity at joint states, batched over leading axes (SI units).

    Build with :func:`tool_kinematics` (Pinocchio) or from any other source of the same
    quantities (e.g. MuJoCo's site Jacobian, which matches Pinocchio's LOCAL_WORLD_ALIGNED
    frame Jacobian); :func:`law_torque` reads it by name.
    """

    p: np.ndarray  # (..., 3) tool position (m, world frame)
    R: np.ndarray  # (..., 3, 3) tool orientation (world <- tool)
    J: np.ndarray  # (..., 6, nq) [J_p; J_w], LOCAL_WORLD_ALIGNED (m/rad, 1)
    g: np.ndarray  # (..., nq) gravity torque g(q) (N m); zeros without gravity compensation
    xdot: np.ndarray  # (..., 3) J_p qdot (m/s)
    w: np.ndarray  # (..., 3) J_w qdot (rad/s)


def tool_kinematics(model, data, frame_id: int, q, qdot, gravity: bool = True) -> Kinematics:
    """:class:`Kinematics` of Pinocchio frame ``frame_id`` at q, qdot (..., nq), float64
    arrays (not validated: callers check their state). One Pinocchio pass per state."""
    nq = q.shape[-1]
    lwa = pin.LOCAL_WORLD_ALIGNED
    if q.ndim == 1:
        J = pin.computeFrameJacobian(model, data, q, frame_id, lwa).reshape(6, nq)  # (6,) for one joint
        oMf = pin.updateFramePlacement(model, data, frame_id)
        g = pin.computeGeneralizedGravity(model, data, q) if gravity else np.zeros(nq)
        return Kinematics(oMf.translation, oMf.rotation, J, g, J[:3] @ qdot, J[3:] @ qdot)
    batch = q.shape[:-1]
    Q = q.reshape(-1, nq)
    n = Q.shape[0]
    J = np.empty((n, 6, nq))
    p = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    g = np.zeros((n, nq))
    for i in range(n):
        J[i] = pin.computeFrameJacobian(model, data, Q[i], frame_id, lwa).reshape(6, nq)
        oMf = pin.updateFramePlacement(model, data, frame_id)
        p[i] = oMf.translation
        R[i] = oMf.rotation
        if gravity:
            g[i] = pin.computeGeneralizedGravity(model, data, Q[i])
    v6 = np.einsum("nij,nj->ni", J, qdot.reshape(n, nq))
    return Kinematics(p.reshape(*batch, 3), R.reshape(*batch, 3, 3), J.reshape(*batch, 6, nq),
                      g.reshape(*batch, nq), v6[:, :3].reshape(*batch, 3), v6[:, 3:].reshape(*batch, 3))


def rotation_error(R: np.ndarray, R_goal: np.ndarray) -> np.ndarray:
    """a = vee((R_e - R_e^T) / 2), R_e = R R_goal^T; |a| = sin(theta). R (..., 3, 3) -> (..., 3).

    The law's own implementation (compiled, shared with the controller's fast path)."""
    R = np.asarray(R, dtype=np.float64)
    flat = np.ascontiguousarray(R.reshape(-1, 3, 3))
    out = np.empty((flat.shape[0], 3))
    _law_kernels.rotation_errors(flat, np.ascontiguousarray(R_goal, dtype=np.float64), out)
    return out.reshape(R.shape[:-2] + (3,))


def rotation_error_reference(R, R_goal) -> np.ndarray:
    """numpy twin of :func:`rotation_error`: a = vee((R_e - R_e^T) / 2), R_e = R R_goal^T,
    R (..., 3, 3) -> (..., 3)."""
    Re = np.asarray(R, dtype=np.float64) @ np.asarray(R_goal, dtype=np.float64).T
    return 0.5 * np.stack([Re[..., 2, 1] - Re[..., 1, 2], Re[..., 0, 2] - Re[..., 2, 0],
                           Re[..., 1, 0] - Re[..., 0, 1]], axis=-1)


def rotation_potential(R, R_goal, stiffness=1.0):
    """V_rot = k |R - R*|_F^2 / 4 = k (3 - tr(R R*^T)) / 2 = k (1 - cos theta) (J), the
    first form (exactly >= 0, accurate near the goal) evaluated. R (..., 3, 3), R_goal
    (3, 3) or (..., 3, 3); k = ``stiffness`` (N m/rad; a scalar or an array broadcasting
    against the leading axes, e.g. the stiffness scale times k_rot per row) -> (...).
    The one numpy form; its compiled twin is
    :func:`es_impedance.control.law_kernel.rotation_potential`."""
    E = np.asarray(R, dtype=np.float64) - R_goal
    return 0.25 * stiffness * np.sum(E * E, axis=(-2, -1))


def law_torque(kin: Kinematics, qdot, u, goal_rotation, rot_stiffness, rot_damping, joint_damping, w_ref=None):
    """The core law for given kinematics and translational force, batched over leading axes:

        tau = g + J_p^T u + J_w^T m_rot - D_q qdot,   m_rot = -k_rot a(R) - D_rot (J_w qdot - w*)

    kin a :class:`Kinematics` (J (..., 6, nq), R (..., 3, 3), g (..., nq)), qdot (..., nq),
    u (..., 3), w_ref = w* (..., 3) the goal's angular velocity (rad/s; default zero, the
    fixed-goal law). Returns (tau (..., nq), m_rot (..., 3)). Compiled
    (:func:`es_impedance.control.law_kernel.law_rows`, the kernel the controller's fast
    path also runs): the batched rollouts that evaluate u for a whole population in one
    policy call use it. Its numpy twin is :func:`law_torque_reference`.
    """
    J = kin.J
    nq = J.shape[-1]
    batch = J.shape[:-2]
    n = int(np.prod(batch)) if batch else 1
    f64 = np.float64
    tau = np.empty((n, nq))
    m_rot = np.empty((n, 3))
    W = np.zeros((n, 3)) if w_ref is None else np.ascontiguousarray(np.broadcast_to(w_ref, batch + (3,)), dtype=f64).reshape(n, 3)
    code = _law_kernels.law_rows(
        np.ascontiguousarray(J, dtype=f64).reshape(n, 6, nq), np.ascontiguousarray(kin.R, dtype=f64).reshape(n, 3, 3),
        np.ascontiguousarray(np.broadcast_to(kin.g, batch + (nq,)), dtype=f64).reshape(n, nq),
        np.ascontiguousarray(qdot, dtype=f64).reshape(n, nq), np.ascontiguousarray(u, dtype=f64).reshape(n, 3),
        np.ascontiguousarray(goal_rotation, dtype=f64), np.ascontiguousarray(np.broadcast_to(rot_damping, (3, 3)), dtype=f64),
        float(rot_stiffness), np.ascontiguousarray(np.broadcast_to(joint_damping, (nq,)), dtype=f64), W, tau, m_rot,
    )
    if code:
        raise NonFiniteOutputError("torque: the law produced a non-finite torque; refusing to return it")
    return tau.reshape(batch + (nq,)), m_rot.reshape(batch + (3,))


def law_torque_reference(kin: Kinematics, qdot, u, goal_rotation, rot_stiffness, rot_damping, joint_damping,
                         w_ref=None):
    """numpy twin of :func:`law_torque` (same arguments, same results to rounding), written
    from the formula: w = J_w qdot, a = :func:`rotation_error_reference`,

        m_rot = -k_rot a - D_rot (w - w*),   tau = g + J_p^T u + J_w^T m_rot - D_q qdot.

    The reference the tests compare the kernel with, and the law of the controller's
    paths the kernel does not serve (:meth:`~es_impedance.control.controller.CartesianESController.terms`,
    ``torque_reference``, policies without a compiled action). Raises
    NonFiniteOutputError when tau is not finite."""
    f64 = np.float64
    J = np.asarray(kin.J, dtype=f64)
    qdot = np.asarray(qdot, dtype=f64)
    Jp, Jw = J[..., :3, :], J[..., 3:, :]
    w = np.einsum("...ij,...j->...i", Jw, qdot)
    e = w if w_ref is None else w - np.asarray(w_ref, dtype=f64)
    Drot = np.broadcast_to(np.asarray(rot_damping, dtype=f64), (3, 3))
    m_rot = -float(rot_stiffness) * rotation_error_reference(kin.R, goal_rotation) - np.einsum("ij,...j->...i", Drot, e)
    with np.errstate(over="ignore", invalid="ignore"):
        tau = (np.asarray(kin.g, dtype=f64) + np.einsum("...ji,...j->...i", Jp, np.asarray(u, dtype=f64))
               + np.einsum("...ji,...j->...i", Jw, m_rot) - np.asarray(joint_damping, dtype=f64) * qdot)
    if not np.isfinite(tau).all():
        raise NonFiniteOutputError("torque: the law produced a non-finite torque; refusing to return it")
    return tau, m_rot


def cartesian_inertia_at(robot, q) -> np.ndarray:
    """Lambda = (J M^-1 J^T)^-1 (6, 6) at joint positions q (validated by the caller):
    [translation; rotation] blocks in kg, kg m and kg m^2; for nq < 6 or a singular q the
    pseudo-inverse, the Cartesian inertia on the directions the tool can move in. Not
    symmetrised (the product is symmetric up to rounding)."""
    J = robot.jacobian(q)
    mobility = J @ np.linalg.solve(robot.mass_matrix(q), J.T)
    return np.linalg.inv(mobility) if np.linalg.matrix_rank(J) == 6 else np.linalg.pinv(mobility)


def default_rot_damping(robot, rot_stiffness: float) -> float:
    """sqrt(lambda_max(Lambda_rot) k_rot) (N m s/rad), Lambda_rot the rotational block of
    the Cartesian inertia (:func:`cartesian_inertia_at`) at the robot's home posture (the
    authors' D_rot = max(sqrt(M_rot K_rot)))."""
    lam = cartesian_inertia_at(robot, robot.q_home)
    return float(math.sqrt(np.linalg.eigvalsh(lam[3:, 3:]).max() * rot_stiffness))
