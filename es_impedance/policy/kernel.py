"""Compiled (numba) fast path of the ES action.

The kernel reads the flat parameter vector directly and applies the structural maps
(ReLU on raw z-weights, clamp on eta, ReLU + eps on the damping diagonal) inline, so
there is no cached copy of the parameters to go stale. ``es_impedance.policy.es_policy`` keeps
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
from ..exceptions import InvalidInputError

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
