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


# ---------------------------------------------------------------------- the goal step
# One compiled call per CartesianESController.update: the speed-limited goal advance, the
# exact payments from the energy tank, the law and the tank credit (es_impedance.tank's
# module docstring, steps 1-4). Its numpy twin is GoalMotion._update_reference.

#: slots of the motion-state array ``ms`` (float64) that update_step reads and writes
(M_KS, M_KT, M_SETTLED, M_ROT_MOVING, M_FEEDFORWARD, M_TANK, M_VMAX, M_WMAX, M_DT, M_P_PREV, M_DT_PREV,
 M_FRAC, M_COST_G, M_COST_S, M_COST_F, M_FF_ON, M_CREDIT, M_MOVED) = range(18)
M_SIZE = 18
#: slots of an EnergyTank's state array ``tk`` (float64; J, but the fill fraction and the count)
T_ENERGY, T_CAPACITY, T_FILL, T_DEPOSITED, T_WITHDRAWN, T_RETURNED, T_SPILLED, T_REFUSED = range(8)
T_SIZE = 8
#: rounding allowance (J): a withdrawal that overdraws by less than this empties the tank
ROUNDING = 1e-12
#: goal-step fractions below this are not taken (the tank is as good as empty)
MIN_FRACTION = 1e-9
BAD_POTENTIAL = 5  # update_step: the shaped potential at a goal is not finite


@njit(cache=True)
def _tank_deposit(tk, joules):
    """Add joules (>= 0) to the tank; what exceeds the capacity spills."""
    e = tk[T_ENERGY] + joules
    if e > tk[T_CAPACITY]:
        tk[T_SPILLED] += e - tk[T_CAPACITY]
        tk[T_ENERGY] = tk[T_CAPACITY]
    else:
        tk[T_ENERGY] = e


@njit(cache=True)
def _tank_withdraw(tk, joules):
    """EnergyTank.withdraw: pay joules (a negative amount is returned); False (nothing
    paid, one refusal counted) when the tank holds less than joules - ROUNDING."""
    if joules <= 0.0:
        tk[T_RETURNED] -= joules
        _tank_deposit(tk, -joules)
        return True
    if joules > tk[T_ENERGY] + ROUNDING:
        tk[T_REFUSED] += 1.0
        return False
    tk[T_WITHDRAWN] += joules
    e = tk[T_ENERGY] - joules
    tk[T_ENERGY] = e if e > 0.0 else 0.0
    return True


@njit(cache=True)
def _exp3(phi, out):
    """out (3, 3) = exp(hat(phi)) (Rodrigues), phi (3,) in rad."""
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if t2 < 1e-8:  # |phi| < 1e-4: Taylor series to t^4 (error < 1e-20)
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
        b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0)
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        h = math.sin(0.5 * t) / t
        b = 2.0 * h * h  # (1 - cos t) / t^2 without cancellation
    # exp = I + a K + b K^2, K^2 = phi phi^T - t2 I
    c = 1.0 - b * t2
    for i in range(3):
        for j in range(3):
            out[i, j] = b * phi[i] * phi[j]
        out[i, i] += c
    out[0, 1] -= a * phi[2]
    out[1, 0] += a * phi[2]
    out[0, 2] += a * phi[1]
    out[2, 0] -= a * phi[1]
    out[1, 2] -= a * phi[0]
    out[2, 1] += a * phi[0]


@njit(cache=True)
def _log3(M, phi):
    """phi (3,) = log(M) of a rotation matrix M (3, 3): the rotation vector, |phi| in [0, pi]."""
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # sin(theta)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)  # cos(theta)
    theta = math.atan2(s, c)
    if c > -0.9:  # theta < 154 deg: the antisymmetric part is well conditioned
        f = theta / s if s > 1e-12 else 1.0 + s * s / 6.0
        phi[0] = f * v0
        phi[1] = f * v1
        phi[2] = f * v2
        return
    # near pi: the axis from the symmetric part (M + M^T) / 2 = c I + (1 - c) n n^T
    k = 0
    if M[1, 1] > M[k, k]:
        k = 1
    if M[2, 2] > M[k, k]:
        k = 2
    d = 1.0 - c
    nk = math.sqrt(max(M[k, k] - c, 0.0) / d)
    n = np.empty(3)
    for i in range(3):
        n[i] = nk if i == k else (M[i, k] + M[k, i]) / (2.0 * d * nk)
    if n[0] * v0 + n[1] * v1 + n[2] * v2 < 0.0:  # sin(theta) n = v
        nk = -1.0
    else:
        nk = 1.0
    nrm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    for i in range(3):
        phi[i] = nk * theta * n[i] / nrm


@njit(cache=True)
def _matmul3(A, B, out, transpose_b):
    """out = A B (transpose_b: A B^T) for (3, 3) matrices."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += A[i, k] * (B[j, k] if transpose_b else B[k, j])
            out[i, j] = s


@njit(cache=True)
def update_step(theta, I, F, off, psi0, J, p, R, qdot, g, Drot, krot, Dq,
                goal_p, goal_R, target_p, target_R, new_p, new_R, v_ref, ms, tk, out, aux):
    """One control step with a moving goal, a stiffness scale and an energy tank (the
    module docstring of es_impedance.tank, steps 1-4), then the law (cartesian_step).

    The tool is at (p, R) with Jacobian J at the measured state; the goal (goal_p, goal_R)
    moves towards (target_p, target_R) by at most ms[M_VMAX] dt m and ms[M_WMAX] dt rad
    (geodesic). With a tank (ms[M_TANK] = 1) the step costs the EXACT change of the
    scaled potential at (p, R),

        dV = ks (V_d(p - p*') + [k_rot |R - R*'|^2 / 4] - V_d(p - p*) - [k_rot |R - R*|^2 / 4])

    (the bracket only while the goal rotation moves), withdrawn from tk (a negative dV is
    returned). If the tank holds less, the goal moves the fraction s = T / dV of the step,
    whose cost is evaluated again and the step dropped (s = 0) if it still exceeds T. Then
    the scale moves towards ms[M_KT], paying (kt - ks) (V_d + k_rot V_rot) at the new goal
    (as far as the tank pays). The law runs at the new goal and scale, with the goal's
    velocity as feed-forward when ms[M_FEEDFORWARD] (v_ref, (6,), written here while the
    goal moves); its sampled injected energy max(P_ff, 0) dt is withdrawn, and without it
    the law runs again with no feed-forward. Last the tank is credited
    fill min(P_diss(previous), P_diss(now)) dt(previous).

    new_p (3,), new_R (3, 3) receive the new goal when ms[M_MOVED] is set on return (only
    when the goal was not settled). ms and tk are updated in place; out (nq,) receives tau,
    aux (4,) the bookkeeping of cartesian_step. Returns 0, the codes of cartesian_step
    (1, 2 for a non-finite tool pose/velocity, checked before any state changes) or
    BAD_POTENTIAL.
    """
    nq = qdot.shape[0]
    for i in range(3):
        if not math.isfinite(p[i]):
            return BAD_X
        for j in range(3):
            if not math.isfinite(R[i, j]):
                return BAD_X
    for j in range(nq):
        if not math.isfinite(qdot[j]):
            return BAD_V
    pre, z, lam, lam2, xe, h1, h2, Lm = _scratch(I)
    x = np.empty(3)
    xd = np.empty(3)
    u = np.empty(3)
    w = np.empty(3)
    m = np.empty(3)
    Me = np.empty((3, 3))
    zero6 = np.zeros(6)
    dt = ms[M_DT]
    tank = ms[M_TANK] != 0.0
    ks = ms[M_KS]
    kt = ms[M_KT]
    settled = ms[M_SETTLED] != 0.0
    frac = 1.0
    cost_g = 0.0
    cost_s = 0.0
    use_ff = False
    gp = goal_p
    gR = goal_R
    ms[M_MOVED] = 0.0
    if not settled or ks != kt:
        base = 0.0
        base_known = False
        if not settled:
            rot_moving = ms[M_ROT_MOVING] != 0.0
            dist = 0.0
            for i in range(3):
                d = target_p[i] - gp[i]
                x[i] = d  # the full translation dp
                dist += d * d
            dist = math.sqrt(dist)
            lim = ms[M_VMAX] * dt
            full_p = dist <= lim
            step_p = xd  # the speed-limited translation
            for i in range(3):
                step_p[i] = x[i] if full_p else x[i] * (lim / dist)
            step_phi = w
            full_r = True
            if rot_moving:
                same = True  # the target rotation is the goal's: no step (log3 of ~I is rounding noise)
                for i in range(3):
                    for j in range(3):
                        if target_R[i, j] != gR[i, j]:
                            same = False
                rot_moving = not same
            if rot_moving:
                _matmul3(target_R, gR, Me, True)
                _log3(Me, step_phi)
                ang = math.sqrt(step_phi[0] ** 2 + step_phi[1] ** 2 + step_phi[2] ** 2)
                alim = ms[M_WMAX] * dt
                full_r = ang <= alim
                if not full_r:
                    for i in range(3):
                        step_phi[i] *= alim / ang
                _exp3(step_phi, Me)
                _matmul3(Me, gR, new_R, False)
            else:
                for i in range(3):
                    step_phi[i] = 0.0
                    for j in range(3):
                        new_R[i, j] = gR[i, j]
            if full_p and full_r:
                for i in range(3):
                    new_p[i] = target_p[i]
                    for j in range(3):
                        new_R[i, j] = target_R[i, j]
            else:
                for i in range(3):
                    new_p[i] = gp[i] + step_p[i]
            if tank:
                T = tk[T_ENERGY]
                for i in range(3):
                    u[i] = p[i] - gp[i]
                v0 = _shaped(theta, I, F, off, psi0, u, pre, z, xe)
                for i in range(3):
                    u[i] = p[i] - new_p[i]
                base = _shaped(theta, I, F, off, psi0, u, pre, z, xe)
                if not (math.isfinite(v0) and math.isfinite(base)):
                    return BAD_POTENTIAL
                if rot_moving:
                    v0 += 0.25 * krot * _frob2(R, gR)
                    base += 0.25 * krot * _frob2(R, new_R)
                cost_g = ks * (base - v0)
                if cost_g > T + ROUNDING:
                    frac = T / cost_g
                    full_p = False
                    full_r = False
                    if frac >= MIN_FRACTION:  # the fraction s of the step, re-evaluated exactly
                        for i in range(3):
                            new_p[i] = gp[i] + frac * step_p[i]
                            u[i] = p[i] - new_p[i]
                        base = _shaped(theta, I, F, off, psi0, u, pre, z, xe)
                        if not math.isfinite(base):
                            return BAD_POTENTIAL
                        if rot_moving:
                            for i in range(3):
                                m[i] = frac * step_phi[i]
                            _exp3(m, Me)
                            _matmul3(Me, gR, new_R, False)
                            base += 0.25 * krot * _frob2(R, new_R)
                        cost_g = ks * (base - v0)
                    if frac < MIN_FRACTION or cost_g > T + ROUNDING:  # empty, or not convex along the rotation
                        frac = 0.0
                        cost_g = 0.0
                        base = v0
                        for i in range(3):
                            new_p[i] = gp[i]
                            for j in range(3):
                                new_R[i, j] = gR[i, j]
                _tank_withdraw(tk, cost_g)
                base_known = rot_moving
            for i in range(3):
                v_ref[i] = (new_p[i] - gp[i]) / dt
                v_ref[3 + i] = (frac * step_phi[i]) / dt
            gp = new_p
            gR = new_R
            ms[M_MOVED] = 1.0
            ms[M_SETTLED] = 1.0 if (full_p and full_r) else 0.0
            if full_r:
                ms[M_ROT_MOVING] = 0.0
        else:
            for i in range(6):
                v_ref[i] = 0.0
        if ks != kt:
            if not tank:
                ks = kt
            else:
                if not base_known:
                    for i in range(3):
                        u[i] = p[i] - gp[i]
                    base = _shaped(theta, I, F, off, psi0, u, pre, z, xe)
                    if not math.isfinite(base):
                        return BAD_POTENTIAL
                    base += 0.25 * krot * _frob2(R, gR)
                cost_s = (kt - ks) * base
                if cost_s <= tk[T_ENERGY] + ROUNDING:
                    ks = kt
                else:
                    k_new = ks + tk[T_ENERGY] / base
                    cost_s = (k_new - ks) * base
                    ks = k_new
                _tank_withdraw(tk, cost_s)
            ms[M_KS] = ks
        if ms[M_FEEDFORWARD] != 0.0 and frac > 0.0:
            for i in range(6):
                if v_ref[i] != 0.0:
                    use_ff = True
    vr = v_ref if use_ff else zero6
    code = _law(theta, I, F, off, psi0, J, p, R, qdot, g, gp, gR, Drot, krot, Dq, ks, vr, out, aux,
                x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm)
    if code != 0:
        return code
    cost_f = 0.0
    credit = 0.0
    if tank:
        if use_ff and aux[2] > 0.0:
            cost_f = aux[2] * dt
            if not _tank_withdraw(tk, cost_f):
                cost_f = 0.0
                use_ff = False
                code = _law(theta, I, F, off, psi0, J, p, R, qdot, g, gp, gR, Drot, krot, Dq, ks, zero6, out,
                            aux, x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm)
                if code != 0:
                    return code
        P = aux[1]
        prev = ms[M_P_PREV]
        if prev >= 0.0:
            credit = tk[T_FILL] * (P if P < prev else prev) * ms[M_DT_PREV]
            tk[T_DEPOSITED] += credit
            _tank_deposit(tk, credit)
        ms[M_P_PREV] = P
        ms[M_DT_PREV] = dt
    ms[M_FRAC] = frac
    ms[M_COST_G] = cost_g
    ms[M_COST_S] = cost_s
    ms[M_COST_F] = cost_f
    ms[M_FF_ON] = 1.0 if use_ff else 0.0
    ms[M_CREDIT] = credit
    return 0


@njit(cache=True)
def check_goal(p, R, goal_R, shoulder, reach):
    """Fast check of a goal pose for set_goal: 0 when p (3,) is finite and within ``reach``
    (m) of ``shoulder`` and R (3, 3) is a rotation (orthonormal to 1e-6, det > 0) equal to
    goal_R; 1 the same but R != goal_R; -1 otherwise (the caller's full check then names
    what is wrong)."""
    d = 0.0
    for i in range(3):
        if not math.isfinite(p[i]):
            return -1
        e = p[i] - shoulder[i]
        d += e * e
    if math.sqrt(d) > reach:
        return -1
    for i in range(3):
        for j in range(3):
            if not math.isfinite(R[i, j]):
                return -1
            s = 0.0
            for k in range(3):
                s += R[k, i] * R[k, j]
            if abs(s - (1.0 if i == j else 0.0)) > 1e-6:
                return -1
    det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
           + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    if det < 0.0:
        return -1
    for i in range(3):
        for j in range(3):
            if R[i, j] != goal_R[i, j]:
                return 1
    return 0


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
