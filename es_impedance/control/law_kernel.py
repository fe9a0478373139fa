"""Compiled (numba) kernels of the Cartesian law.

The compiled form of the law's rotational term, J^T assembly, rotation potential and
shaped potential V_d: the controller's fast path (:func:`cartesian_step`), its goal step
(:mod:`es_impedance.control.goal_step_kernel`) and the batched task rollouts
(:func:`law_rows`) call these. The translational part is the ES action of
:mod:`es_impedance.policy.kernel` (same tables, same return codes; 4 when the torque is
not finite). The numpy twins, which the tests compare these with:
:func:`es_impedance.control.law.rotation_error_reference` (:func:`rotation_errors`),
:func:`es_impedance.control.law.law_torque_reference` (:func:`law_rows`),
:func:`es_impedance.control.law.rotation_potential` (:func:`rotation_potential`), the
and the controller's
``law_step_reference`` (:func:`cartesian_step`, in :mod:`es_impedance.control.step`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..policy.kernel import action_one, potential_value, scratch

__all__ = ["rotation_errors", "law_rows", "rotation_potential", "cartesian_step", "cartesian_step_into"]


@njit(cache=True, inline="always")
def _rotation_vee(R, goal_R, a):
    """a = vee((R_e - R_e^T) / 2), R_e = R goal_R^T (|a| = sin theta), into a (3,)."""
    # R_e[i, j] = sum_k R[i, k] goal_R[j, k]; only the off-diagonal pairs are needed
    r21 = R[2, 0] * goal_R[1, 0] + R[2, 1] * goal_R[1, 1] + R[2, 2] * goal_R[1, 2]
    r12 = R[1, 0] * goal_R[2, 0] + R[1, 1] * goal_R[2, 1] + R[1, 2] * goal_R[2, 2]
    r02 = R[0, 0] * goal_R[2, 0] + R[0, 1] * goal_R[2, 1] + R[0, 2] * goal_R[2, 2]
    r20 = R[2, 0] * goal_R[0, 0] + R[2, 1] * goal_R[0, 1] + R[2, 2] * goal_R[0, 2]
    r10 = R[1, 0] * goal_R[0, 0] + R[1, 1] * goal_R[0, 1] + R[1, 2] * goal_R[0, 2]
    r01 = R[0, 0] * goal_R[1, 0] + R[0, 1] * goal_R[1, 1] + R[0, 2] * goal_R[1, 2]
    a[0] = 0.5 * (r21 - r12)
    a[1] = 0.5 * (r02 - r20)
    a[2] = 0.5 * (r10 - r01)


@njit(cache=True)
def rotation_errors(R, goal_R, out):
    """Batched _rotation_vee: R (N, 3, 3), out (N, 3)."""
    for n in range(R.shape[0]):
        _rotation_vee(R[n], goal_R, out[n])


@njit(cache=True, inline="always")
def _law_row(J, R, g, qdot, u, goal_R, Drot, krot, Dq, w_ref, w, m, tau):
    """tau = g + J_p^T u + J_w^T m - D_q qdot with m = -krot vee(skew(R goal_R^T))
    - Drot (w - w_ref), w = J_w qdot, for one state; w_ref (3,) the goal's angular
    velocity (zero without feed-forward); w, m (3,) and tau (nq,) are outputs. False if
    tau is not finite."""
    nq = qdot.shape[0]
    for i in range(3):
        s = 0.0
        for j in range(nq):
            s += J[3 + i, j] * qdot[j]
        w[i] = s
    _rotation_vee(R, goal_R, m)
    e0 = w[0] - w_ref[0]
    e1 = w[1] - w_ref[1]
    e2 = w[2] - w_ref[2]
    for i in range(3):
        m[i] = -krot * m[i] - (Drot[i, 0] * e0 + Drot[i, 1] * e1 + Drot[i, 2] * e2)
    ok = True
    for j in range(nq):
        t = g[j] - Dq[j] * qdot[j]
        for i in range(3):
            t += J[i, j] * u[i] + J[3 + i, j] * m[i]
        tau[j] = t
        if not math.isfinite(t):
            ok = False
    return ok


@njit(cache=True, nogil=True)  # nogil: rollout threads (issue 13)
def law_rows(J, R, g, qdot, u, goal_R, Drot, krot, Dq, W_ref, tau, m):
    """_law_row for N states: J (N, 6, nq), R (N, 3, 3), g/qdot/tau (N, nq), u/m/W_ref
    (N, 3). Returns 0, or 4 when a torque is not finite."""
    w = np.empty(3)
    ok = True
    for n in range(J.shape[0]):
        ok &= _law_row(J[n], R[n], g[n], qdot[n], u[n], goal_R, Drot, krot, Dq, W_ref[n], w, m[n], tau[n])
    return 0 if ok else 4


@njit(cache=True, inline="always")
def _frob2(A, B):
    """|A - B|_F^2 of two (3, 3) matrices."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            d = A[i, j] - B[i, j]
            s += d * d
    return s


@njit(cache=True, inline="always")
def rotation_potential(R, goal_R, k):
    """V_rot = k |R - R*|_F^2 / 4 (J), R and goal_R (3, 3), k (N m/rad): the compiled form
    of :func:`es_impedance.control.law.rotation_potential`."""
    return 0.25 * k * _frob2(R, goal_R)


@njit(cache=True)
def cartesian_step_into(theta, I, F, off, psi0, J, p, R, qdot, g, goal_p, goal_R, Drot, krot, Dq, ks, v_ref, out, aux,
         x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm):
    """:func:`cartesian_step` with its work arrays given (x, xd, u, w, m (3,) and the
    action's scratch arrays), for callers that evaluate it more than once per call."""
    nq = qdot.shape[0]
    for i in range(3):
        x[i] = p[i] - goal_p[i]
        s = 0.0
        for j in range(nq):
            s += J[i, j] * qdot[j]
        xd[i] = s - v_ref[i]
    code = action_one(theta, I, F, off, x, xd, u, pre, z, lam, lam2, xe, h1, h2, Lm)
    if code != 0:
        return code
    # action_one leaves L in Lm and L^T v in h2: D v = L (L^T v) + d_min v; u = -grad V_d - D v
    dmin = F[2]
    vd = potential_value(theta, I, F, x, z, psi0)
    pdiss = 0.0
    pff = 0.0
    for i in range(3):
        dv = dmin * xd[i]
        for j in range(i + 1):
            dv += Lm[i, j] * h2[j]
        if ks != 1.0:
            u[i] = ks * (u[i] + dv) - dv
        pdiss += xd[i] * dv
        pff -= v_ref[i] * dv
    w_ref = v_ref[3:]
    if not _law_row(J, R, g, qdot, u, goal_R, Drot, ks * krot, Dq, w_ref, w, m, out):
        return 4
    for i in range(3):
        ei = w[i] - w_ref[i]
        de = Drot[i, 0] * (w[0] - w_ref[0]) + Drot[i, 1] * (w[1] - w_ref[1]) + Drot[i, 2] * (w[2] - w_ref[2])
        pdiss += ei * de
        pff -= w_ref[i] * de
    for j in range(nq):
        pdiss += Dq[j] * qdot[j] * qdot[j]
    aux[0] = vd
    aux[1] = pdiss
    aux[2] = pff
    aux[3] = rotation_potential(R, goal_R, 1.0)
    return 0


@njit(cache=True)
def cartesian_step(theta, I, F, off, psi0, J, p, R, qdot, g, goal_p, goal_R, Drot, krot, Dq, ks, v_ref, out, aux):
    """The Cartesian law with stiffness scale ks and velocity feed-forward v_ref (6,) =
    [xdot*; w*] (zeros: the plain law), tau written into out:

        u = -ks grad V_d(x) - D(xdot - xdot*) (xdot - xdot*),   x = p - p*
        tau = g + J_p^T u + J_w^T (-ks krot a(R) - Drot (w - w*)) - D_q qdot

    (u from the compiled policy, the rest from _law_row). aux (4,) receives the energy
    bookkeeping at this state: [0] V_d(x) (J, unscaled), [1] the dissipated power
    e_v^T D e_v + e_w^T Drot e_w + qdot^T D_q qdot (W, e_v = xdot - xdot*, e_w = w - w*),
    [2] the power the feed-forward injects, -(xdot*^T D e_v + w*^T Drot e_w) (W),
    [3] |R - R*|_F^2 / 4 = V_rot / krot (unscaled). psi0 = Psi(offset) of the centring.
    Return codes as for the action; 4 when tau is not finite.
    """
    pre, z, lam, lam2, xe, h1, h2, Lm = scratch(I)
    return cartesian_step_into(theta, I, F, off, psi0, J, p, R, qdot, g, goal_p, goal_R, Drot, krot, Dq, ks, v_ref, out, aux,
                np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), pre, z, lam, lam2, xe, h1, h2, Lm)
