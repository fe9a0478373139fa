"""An arm's Cartesian inertia, for a spring-damper given as a stiffness and a damping ratio.

The translational Cartesian (operational-space) inertia of the tool at q:

    Lambda(q) = (J(q) M(q)^-1 J(q)^T)^-1          (6, 6), J = [J_p; J_w] the tool Jacobian
    Lambda_p  = Lambda[:3, :3]                      (3, 3) kg

(the pseudo-inverse where J has rank < 6: the inertia on the directions the tool can move
in). Lambda_p is the mass a force at the tool feels while the tool's rotation is held: the
controller holds the rotation with its rotational spring and damping, so Lambda_p (not
the larger-mobility (J_p M^-1 J_p^T)^-1 of a freely rotating tool) is the mass the
translational spring moves. For a step along world axis i the tool moves along e_i, so the
mass of that mode is m_i = e_i^T Lambda_p e_i = (Lambda_p)_ii: :func:`damping_for_ratio`
uses the diagonal (the policy's axes are the world axes; the coupling terms of Lambda_p are
not representable by a diagonal damper and are left out).

    damping_for_ratio(robot, K, zeta) = 2 zeta sqrt(K_i (Lambda_p)_ii)   (N s/m, per axis)

evaluated at ``q`` (default the robot's home, where the goal of a step response starts).
Lambda varies along a path, so the realised damping ratio is zeta only near q.

Other damping acts on the tool too: the controller's joint damping D_q and the arm's own
(passive joint damping, friction). A joint-space damping B (N m s/rad) acts on the tool as
the Cartesian damping (dynamically consistent projection, J^+ = M^-1 J^T Lambda)

    D_B = (J^+)^T B J^+ = Lambda J M^-1 B M^-1 J^T Lambda,   translational block (N s/m)

and ``damping_for_ratio(..., joint_damping=B)`` subtracts its diagonal, so that the policy's
damping plus D_B realise zeta. (YuMi's MJCF has passive joint damping of up to
1.09 N m s/rad: about 11 to 15 N s/m at the tool at home, 15 % of a critical 97 N s/m.)

Coupled inertia (``coupled=True``): Lambda_p is not diagonal (Panda at home: Lambda_xz =
4.3 kg against Lambda_zz = 9.8 kg), so a step along one axis moves two modes, and a
diagonal damper leaves each of them off critical. The modal damping
(:func:`es_impedance.policy.impedance.modal_damping`)

    D = Lambda_p Phi diag(2 zeta w_j) Phi^T Lambda_p - D_B,   K Phi = Lambda_p Phi diag(w_j^2)

gives every translational mode the ratio zeta (the full D_B is subtracted), a (3, 3) matrix
that ESPolicy.from_impedance takes as ``damping``.

Both designs take the rotation as held (Lambda_p is the inertia with the rotation held by
the controller's rotational spring). That is true when the rotation's own loop is much
faster than the translation's; with a soft rotational spring the tool pitches during a step
and the rotational and translational modes mix (the authors' k_rot = 4 N m/rad on Panda:
rotational modes near 3 to 5 rad/s, the z mode at 7 rad/s, and the z step settles 9 % late
whatever the translational damping). :func:`rotational_stiffness_for` gives the k_rot whose
slowest rotational mode is ``separation`` times the fastest translational one:

    k_rot = separation^2 max_j w_j^2 lambda_max(Lambda_rot)      (N m/rad)

with Lambda_rot = Lambda[3:, 3:] (kg m^2). Measured (tests/test_from_impedance.py, MuJoCo
at 1 kHz, K = 500 N/m, zeta = 1, coupled, separation 3): the 3 cm steps along x, y and z
settle within 5 % of the critically damped spring-damper with mass Lambda_ii on YuMi and
Panda.
"""

from __future__ import annotations

import numpy as np

from .._validation import positive_float
from ..exceptions import InvalidInputError
from ..policy.impedance import damping_from_ratio, per_axis, spring_damper_gains
from .law import cartesian_inertia_at

__all__ = ["cartesian_inertia", "translational_inertia", "joint_damping_at_tool", "damping_for_ratio",
           "rotational_stiffness_for"]


def _robot_q(robot, q):
    if not all(hasattr(robot, a) for a in ("jacobian", "mass_matrix", "q_home")):
        raise InvalidInputError(f"robot: expected a RobotModel (es_impedance.load_robot), got {type(robot).__name__}")
    return robot.q_home if q is None else robot.check_q(q)


def cartesian_inertia(robot, q=None) -> np.ndarray:
    """Lambda = (J M^-1 J^T)^-1 (6, 6) at q (default home): [translation; rotation] blocks
    in kg, kg m and kg m^2 (pseudo-inverse when J has rank < 6)."""
    lam = cartesian_inertia_at(robot, _robot_q(robot, q))
    return 0.5 * (lam + lam.T)


def translational_inertia(robot, q=None) -> np.ndarray:
    """Lambda_p = Lambda[:3, :3] (3, 3) kg, the tool's translational Cartesian inertia with
    its rotation held (see the module docstring), at q (default home)."""
    return cartesian_inertia(robot, q)[:3, :3].copy()


def _positive_definite_inertia(robot, q) -> np.ndarray:
    """Lambda_p (3, 3) kg at q, refused unless finite and positive definite."""
    lam = translational_inertia(robot, q)
    m = np.diag(lam)
    if not (np.isfinite(lam).all() and (m > 0).all() and np.linalg.eigvalsh(lam).min() > 0):
        raise InvalidInputError(
            f"robot: its translational Cartesian inertia at q has diagonal {m.tolist()} kg; expected a positive-definite "
            "matrix (a singular configuration? choose another q)")
    return lam


def rotational_stiffness_for(robot, stiffness, separation: float = 3.0, q=None) -> float:
    """k_rot = separation^2 max_j w_j^2 lambda_max(Lambda_rot) (N m/rad): the rotational
    stiffness whose slowest rotational mode is ``separation`` (> 0) times faster than the
    fastest mode w_j of the translational spring ``stiffness`` K (N/m, scalar or per axis) on
    the arm's translational inertia at q (default home), so that the rotation is held while
    the translation moves (module docstring). Pass it as the controller's ``rot_stiffness``."""
    import scipy.linalg

    separation = positive_float(separation, "separation", unit="a frequency ratio")
    K = per_axis(stiffness, "stiffness", 3, "N/m")
    q = _robot_q(robot, q)
    w2 = scipy.linalg.eigh(np.diag(K), _positive_definite_inertia(robot, q), eigvals_only=True)  # K phi = w^2 Lambda phi
    lam_rot = np.linalg.eigvalsh(cartesian_inertia(robot, q)[3:, 3:]).max()
    return separation ** 2 * float(w2.max()) * float(lam_rot)


def joint_damping_at_tool(robot, joint_damping, q=None) -> np.ndarray:
    """D_B = (Lambda J M^-1 B M^-1 J^T Lambda)[:3, :3] (3, 3) N s/m: the translational
    Cartesian damping that the joint damping B = diag(joint_damping) (N m s/rad, scalar or
    per joint, >= 0) applies at the tool at q (default home)."""
    q = _robot_q(robot, q)
    try:
        b = np.broadcast_to(np.asarray(joint_damping, dtype=np.float64), (robot.nq,))
    except (TypeError, ValueError):
        b = None
    if b is None or isinstance(joint_damping, bool) or not np.isfinite(b).all() or (b < 0).any():
        raise InvalidInputError(
            f"joint_damping: expected finite values >= 0 (N m s/rad), a scalar or {robot.nq} of them, got {joint_damping!r}")
    J = robot.jacobian(q)
    lam = cartesian_inertia(robot, q)
    Jbar = np.linalg.solve(robot.mass_matrix(q), J.T) @ lam  # J^+ (nq, 6), dynamically consistent
    return (Jbar.T @ (b[:, None] * Jbar))[:3, :3]


def damping_for_ratio(robot, stiffness, damping_ratio, q=None, joint_damping=None, coupled: bool = False) -> np.ndarray:
    """Per-axis damping D_i = 2 zeta_i sqrt(K_i (Lambda_p)_ii) - (D_B)_ii (N s/m), (3,): the
    damping that gives the tool's motion along world axis i the damping ratio zeta_i with
    the arm's own translational inertia at q (default home). stiffness K (N/m) and
    damping_ratio zeta are scalars or per axis; joint_damping B (N m s/rad, default none):
    the joint damping that acts besides the policy (the controller's D_q, the arm's passive
    damping), whose Cartesian equivalent D_B is subtracted (see the module docstring).
    ``coupled=True``: the modal damping of the full Lambda_p, a (3, 3) matrix giving every
    translational mode the ratio zeta (a scalar), less the full D_B. Pass the result as
    ``ESPolicy.from_impedance(K, damping=...)``."""
    if not isinstance(coupled, bool):
        raise InvalidInputError(f"coupled: expected True or False, got {coupled!r}")
    K = per_axis(stiffness, "stiffness", 3, "N/m")
    zeta = per_axis(damping_ratio, "damping_ratio", 3, "dimensionless; 1 = critically damped")
    if coupled:  # the modal damping of the policy's own rule (one ratio for every mode)
        _, D = spring_damper_gains(K, damping_ratio=damping_ratio,
                                   mass=_positive_definite_inertia(robot, _robot_q(robot, q)), dim=3)
        if joint_damping is not None:
            D_B = joint_damping_at_tool(robot, joint_damping, q)
            D = D - 0.5 * (D_B + D_B.T)
            if np.linalg.eigvalsh(D).min() <= 0:
                raise InvalidInputError(
                    f"joint_damping: its damping at the tool alone exceeds the modal damping of ratio {zeta[0]:g} "
                    f"in some direction; lower it or raise the damping ratio")
        return D
    m = np.diag(translational_inertia(robot, q))
    if not (np.isfinite(m).all() and (m > 0).all()):
        raise InvalidInputError(
            f"robot: its translational Cartesian inertia at q has diagonal {m.tolist()} kg; expected finite values > 0 "
            "(a singular configuration? choose another q)")
    D = damping_from_ratio(K, zeta, m)
    if joint_damping is not None:
        D = D - np.diag(joint_damping_at_tool(robot, joint_damping, q))
        if (D <= 0).any():
            raise InvalidInputError(
                f"joint_damping: its damping at the tool alone exceeds the damping of ratio {zeta.tolist()} "
                f"({(D + np.diag(joint_damping_at_tool(robot, joint_damping, q))).tolist()} N s/m); lower it or raise "
                "the damping ratio")
    return D
