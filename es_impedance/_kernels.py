"""Compiled (numba) fast path of the ES action.

The kernel reads the flat parameter vector directly and applies the structural maps
(ReLU on raw z-weights, clamp on eta, ReLU + eps on the damping diagonal) inline, so
there is no cached copy of the parameters to go stale. ``es_impedance.policy`` keeps
the vectorised numpy implementation as the reference; tests compare the two.

Index table ``I`` (int64):
    [0] dim  [1] ICNN layers (incl. output)  [2] activation code  [3] damping layers
    [4] lower-triangle outputs  [5] eta offset  [6] max width  [7] unused
    then 4 ints per ICNN layer:     n_out, off_Wz (-1 for layer 0), off_Wx, off_b (-1)
    then 4 ints per diag layer:     n_out, n_in, off_W, off_b
    then 4 ints per lower layer:    n_out, n_in, off_W, off_b
Float table ``F``: [smoothing, eps, d_min, eta_lo, eta_hi].
Return codes: 0 ok, 1 x not finite, 2 v not finite, 3 result not finite.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .activations import KERNEL_NONE, KERNEL_SMOOTH_RELU, KERNEL_SOFTPLUS
from .exceptions import InvalidInputError

HEADER = 8
OK, BAD_X, BAD_V, BAD_OUT = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _g(a, code, d):
    if code == 0:
        if a <= 0.0:
            return 0.0
        if a < d:
            return a * a / (2.0 * d)
        return a - 0.5 * d
    # softplus, stable
    if a > 0.0:
        return a + math.log1p(math.exp(-a))
    return math.log1p(math.exp(a))


@njit(cache=True, inline="always")
def _dg(a, code, d):
    if code == 0:
        if a <= 0.0:
            return 0.0
        if a < d:
            return a / d
        return 1.0
    if a >= 0.0:
        return 1.0 / (1.0 + math.exp(-a))
    e = math.exp(a)
    return e / (1.0 + e)


@njit(cache=True, inline="always")
def _icnn_forward(theta, I, F, xe, pre, z):
    """ICNN forward pass at xe = x + offset: pre-activations pre[k, i], outputs z[k, i];
    Psi(xe) = z[I[1] - 1, 0]."""
    dim = I[0]
    nk = I[1]
    code = I[2]
    d = F[0]
    nprev = 0
    for k in range(nk):
        base = HEADER + 4 * k
        n = I[base]
        owz = I[base + 1]
        owx = I[base + 2]
        ob = I[base + 3]
        for i in range(n):
            s = 0.0
            if ob >= 0:
                s = theta[ob + i]
            row = owx + i * dim
            for j in range(dim):
                s += theta[row + j] * xe[j]
            if k > 0:
                rowz = owz + i * nprev
                for j in range(nprev):
                    w = theta[rowz + j]
                    if w > 0.0:
                        s += w * z[k - 1, j]
            pre[k, i] = s
            z[k, i] = _g(s, code, d)
        nprev = n


@njit(cache=True)
def _action_one(theta, I, F, off, x, v, out, pre, z, lam, lam2, xe, h1, h2, Lm):
    dim = I[0]
    nk = I[1]
    code = I[2]
    nd = I[3]
    nl = I[4]
    eoff = I[5]
    d = F[0]
    eps = F[1]
    dmin = F[2]
    lo = F[3]
    hi = F[4]
    for j in range(dim):
        if not math.isfinite(x[j]):
            return 1
        if not math.isfinite(v[j]):
            return 2
        xe[j] = x[j] + off[j]
    _icnn_forward(theta, I, F, xe, pre, z)
    # ---- ICNN backward: out[:] accumulates grad Psi
    for j in range(dim):
        out[j] = 0.0
    lam[0] = 1.0
    for k in range(nk - 1, -1, -1):
        base = HEADER + 4 * k
        n = I[base]
        owz = I[base + 1]
        owx = I[base + 2]
        for i in range(n):
            lam[i] = lam[i] * _dg(pre[k, i], code, d)  # now delta
            row = owx + i * dim
            for j in range(dim):
                out[j] += lam[i] * theta[row + j]
        if k > 0:
            np_ = I[base - 4]
            for j in range(np_):
                lam2[j] = 0.0
            for i in range(n):
                di = lam[i]
                if di != 0.0:
                    rowz = owz + i * np_
                    for j in range(np_):
                        w = theta[rowz + j]
                        if w > 0.0:
                            lam2[j] += di * w
            for j in range(np_):
                lam[j] = lam2[j]
    # ---- damping: L(v)
    for i in range(dim):
        for j in range(dim):
            Lm[i, j] = 0.0
    for net in range(2):
        nlay = nd
        if net == 1:
            if nl == 0:
                break
        start = HEADER + 4 * nk + 4 * nd * net
        for j in range(dim):
            h1[j] = v[j]
        nin = dim
        for layer in range(nlay):
            base = start + 4 * layer
            n = I[base]
            ow = I[base + 2]
            ob = I[base + 3]
            for i in range(n):
                s = theta[ob + i]
                row = ow + i * nin
                for j in range(nin):
                    s += theta[row + j] * h1[j]
                if layer < nlay - 1:
                    s = math.tanh(s)
                h2[i] = s
            for i in range(n):
                h1[i] = h2[i]
            nin = n
        if net == 0:
            for i in range(dim):
                a = h1[i]
                Lm[i, i] = (a if a > 0.0 else 0.0) + eps
        else:
            c = 0
            for i in range(1, dim):
                for j in range(i):
                    Lm[i, j] = h1[c]
                    c += 1
    # ---- D v = L (L^T v) + d_min v ; u = -S x - grad Psi - D v
    for j in range(dim):
        t = 0.0
        for i in range(j, dim):
            t += Lm[i, j] * v[i]
        h2[j] = t
    ok = True
    for i in range(dim):
        dv = dmin * v[i]
        for j in range(i + 1):
            dv += Lm[i, j] * h2[j]
        e = theta[eoff + i]
        e = lo if e < lo else (hi if e > hi else e)
        u = -e * x[i] - out[i] - dv
        out[i] = u
        if not math.isfinite(u):
            ok = False
    return 0 if ok else 3


@njit(cache=True)
def _scratch(I):
    """Work arrays of _action_one: pre, z, lam, lam2, xe, h1, h2, Lm."""
    nk = I[1]
    w = I[6]
    dim = I[0]
    return (
        np.empty((nk, w)), np.empty((nk, w)), np.empty(w), np.empty(w), np.empty(dim),
        np.empty(w), np.empty(w), np.empty((dim, dim)),
    )


@njit(cache=True)
def action_single(theta, I, F, off, x, v, out):
    pre, z, lam, lam2, xe, h1, h2, Lm = _scratch(I)
    return _action_one(theta, I, F, off, x, v, out, pre, z, lam, lam2, xe, h1, h2, Lm)


@njit(cache=True, nogil=True)  # nogil: rollout threads run members in parallel
def action_population(theta, I, F, off, x, v, out):
    """theta (P, n), off (P, dim), x/v/out (P, B, dim)."""
    pre, z, lam, lam2, xe, h1, h2, Lm = _scratch(I)
    P = x.shape[0]
    B = x.shape[1]
    for p in range(P):
        for b in range(B):
            code = _action_one(
                theta[p], I, F, off[p], x[p, b], v[p, b], out[p, b], pre, z, lam, lam2, xe, h1, h2, Lm
            )
            if code != 0:
                return code
    return 0


#: activation kernel ids the compiled code implements (0 smooth ReLU, 1 softplus)
COMPILED_CODES = frozenset({KERNEL_SMOOTH_RELU, KERNEL_SOFTPLUS})


def build_tables(policy) -> tuple[np.ndarray, np.ndarray]:
    """Index and float tables for ``policy`` (an ESPolicy)."""
    pot = policy.potential_net
    damp = policy.damping_net
    base_p = policy.layout["potential"].offset
    base_d = policy.layout["damping"].offset
    base_e = policy.layout["eta"].offset
    if pot.activation.kernel_code not in COMPILED_CODES | {KERNEL_NONE}:
        raise InvalidInputError(
            f"activation {pot.activation.name!r}: kernel_code {pot.activation.kernel_code!r} has no compiled kernel "
            f"(compiled: {sorted(COMPILED_CODES)}); use the numpy path (KERNEL_NONE)"
        )
    ints = [pot.dim, pot.num_layers, pot.activation.kernel_code, damp.num_layers, damp.num_lower, base_e]
    widths = list(pot.widths) + list(damp.hidden) + [pot.dim, max(damp.num_lower, 1)]
    ints += [max(widths), 0]
    L = pot.layout
    for k, n in enumerate(pot.widths):
        ints += [
            n,
            base_p + L[f"Wz{k}"].offset if k > 0 else -1,
            base_p + L[f"Wx{k}"].offset,
            base_p + L[f"b{k}"].offset if pot.bias else -1,
        ]
    for net in damp.nets:
        for j in range(damp.num_layers):
            W = damp.layout[f"{net}.W{j}"]
            ints += [W.shape[0], W.shape[1], base_d + W.offset, base_d + damp.layout[f"{net}.b{j}"].offset]
    smoothing = pot.activation.params.get("smoothing", 1.0)
    floats = [smoothing, damp.eps, damp.d_min, policy.eta_bounds[0], policy.eta_bounds[1]]
    return np.asarray(ints, dtype=np.int64), np.asarray(floats, dtype=np.float64)


# ---------------------------------------------------------------------- the Cartesian law
# One implementation of the law's rotational term and J^T assembly, compiled; the
# controller's fast path (cartesian_torque), its numpy reference (law_torque in
# es_impedance.cartesian), terms() and the batched task rollouts all call these.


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


@njit(cache=True)
def _law(theta, I, F, off, psi0, J, p, R, qdot, g, goal_p, goal_R, Drot, krot, Dq, ks, v_ref, out, aux,
         x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm):
    """cartesian_step with its work arrays given (x, xd, u, w, m (3,) and _scratch(I))."""
    nq = qdot.shape[0]
    for i in range(3):
        x[i] = p[i] - goal_p[i]
        s = 0.0
        for j in range(nq):
            s += J[i, j] * qdot[j]
        xd[i] = s - v_ref[i]
    code = _action_one(theta, I, F, off, x, xd, u, pre, z, lam, lam2, xe, h1, h2, Lm)
    if code != 0:
        return code
    # _action_one leaves L in Lm and L^T v in h2: D v = L (L^T v) + d_min v; u = -grad V_d - D v
    dmin = F[2]
    lo = F[3]
    hi = F[4]
    eoff = I[5]
    vd = z[I[1] - 1, 0] - psi0
    pdiss = 0.0
    pff = 0.0
    for i in range(3):
        dv = dmin * xd[i]
        for j in range(i + 1):
            dv += Lm[i, j] * h2[j]
        if ks != 1.0:
            u[i] = ks * (u[i] + dv) - dv
        e = theta[eoff + i]
        e = lo if e < lo else (hi if e > hi else e)
        vd += 0.5 * e * x[i] * x[i]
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
    aux[3] = 0.25 * _frob2(R, goal_R)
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
    pre, z, lam, lam2, xe, h1, h2, Lm = _scratch(I)
    return _law(theta, I, F, off, psi0, J, p, R, qdot, g, goal_p, goal_R, Drot, krot, Dq, ks, v_ref, out, aux,
                np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), pre, z, lam, lam2, xe, h1, h2, Lm)


@njit(cache=True)
def _shaped(theta, I, F, off, psi0, x, pre, z, xe):
    """V_d(x) with the work arrays given; NaN when x or the result is not finite."""
    dim = I[0]
    nk = I[1]
    for j in range(dim):
        if not math.isfinite(x[j]):
            return np.nan
        xe[j] = x[j] + off[j]
    _icnn_forward(theta, I, F, xe, pre, z)
    vd = z[nk - 1, 0] - psi0
    for i in range(dim):
        e = theta[I[5] + i]
        e = F[3] if e < F[3] else (F[4] if e > F[4] else e)
        vd += 0.5 * e * x[i] * x[i]
    return vd if math.isfinite(vd) else np.nan


@njit(cache=True)
def shaped_potential(theta, I, F, off, psi0, x):
    """V_d(x) = 1/2 x^T S x + Psi(x + off) - psi0 (J), by the same compiled ICNN forward
    pass as the action; NaN when x or the result is not finite."""
    nk = I[1]
    w = I[6]
    return _shaped(theta, I, F, off, psi0, x, np.empty((nk, w)), np.empty((nk, w)), np.empty(I[0]))


# ---------------------------------------------------------------------- admittance
ACCELERATION, JOINT, SPEED, NEED_MINV = 1, 2, 4, 8


@njit(cache=True)
def virtual_integrate(q, v, a, Minv, h, amax_h, lo, hi, vmax, q_out, v_out):
    """One semi-implicit Euler step of the virtual arm with its reference limits, into
    (q_out, v_out); the compiled twin of ``VirtualArm``'s numpy substep.

    dv = h a, scaled uniformly so |dv_i| <= amax_h_i; v' = v + dv; inelastic M-metric
    impulses (Minv = M^-1 at q) so q + h v' stays in [lo, hi] (at most 3 passes); v'
    scaled uniformly to |v'_i| <= vmax_i; q' = q + h v'. Returns a bit set: ACCELERATION,
    JOINT, SPEED for the limits that acted, or NEED_MINV (outputs unset) when a joint
    stop is needed and Minv is empty (shape (0, 0)): call again with M^-1 at q.
    """
    n = q.shape[0]
    flags = 0
    r = 0.0
    for i in range(n):
        t = abs(h * a[i]) / amax_h[i]
        if t > r:
            r = t
    if r > 1.0:
        flags |= ACCELERATION
    for i in range(n):
        dv = h * a[i]
        if r > 1.0:
            dv = dv / r
        v_out[i] = v[i] + dv
    bad = np.empty(n, dtype=np.bool_)
    for _ in range(3):
        # the set of offending joints is fixed at the start of the pass, as in the numpy path
        any_bad = False
        for i in range(n):
            qn = q[i] + h * v_out[i]
            bad[i] = (qn < lo[i] and v_out[i] < 0.0) or (qn > hi[i] and v_out[i] > 0.0)
            any_bad |= bad[i]
        if not any_bad:
            break
        if Minv.shape[0] == 0:
            return NEED_MINV
        for i in range(n):
            if not bad[i]:
                continue
            vi = v_out[i]
            bound = lo[i] if vi < 0.0 else hi[i]
            target = (bound - q[i]) / h
            if target * vi <= 0.0:
                target = 0.0
            if target != 0.0:
                target = math.copysign(min(abs(target), abs(vi)), vi)
            c = (target - vi) / Minv[i, i]
            for k in range(n):
                v_out[k] += c * Minv[k, i]
        flags |= JOINT
    r = 0.0
    for i in range(n):
        t = abs(v_out[i]) / vmax[i]
        if t > r:
            r = t
    if r > 1.0:
        flags |= SPEED
        for i in range(n):
            v_out[i] /= r
    for i in range(n):
        q_out[i] = q[i] + h * v_out[i]
    return flags
