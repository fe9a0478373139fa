"""Compiled (numba) fast path of the ES action, and of V_d.

The kernel reads the flat parameter vector directly and applies the structural maps
(ReLU on raw z-weights, clamp on eta, ReLU + eps on the damping diagonal) inline, so
there is no cached copy of the parameters to go stale. Its numpy twin, the reference the
tests compare it with, is ``ESPolicy.action_reference`` (:mod:`es_impedance.policy.es_policy`).

The activation is evaluated through the placeholders of :mod:`es_impedance.policy.specialise`:
every function here that reaches them runs only as a copy specialised for a registered
activation's compiled twin, ``specialise(fn, activation_kernel(name))`` (``ESPolicy.compiled``
does this for a policy); unspecialised it raises.

Index table ``I`` (int64):
    [0] dim  [1] ICNN layers (incl. output)  [2] activation's registration number (identifies
    the compiled twin the tables were built for)  [3] damping layers
    [4] lower-triangle outputs  [5] eta offset  [6] max width  [7] unused
    then 4 ints per ICNN layer:     n_out, off_Wz (-1 for layer 0), off_Wx, off_b (-1)
    then 4 ints per diag layer:     n_out, n_in, off_W, off_b
    then 4 ints per lower layer:    n_out, n_in, off_W, off_b
Float table ``F``: [activation's kernel constant, eps, d_min, eta_lo, eta_hi].
Return codes: 0 ok, 1 x not finite, 2 v not finite, 3 result not finite.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .activations import KERNEL_NONE, activation_kernel, registered
from .specialise import activation_slope, activation_value

__all__ = ["HEADER", "OK", "BAD_X", "BAD_V", "BAD_OUT", "icnn_forward", "action_one", "scratch", "action_single",
           "action_population", "potential_value", "shaped_potential_at", "shaped_potential", "build_tables"]

HEADER = 8
OK, BAD_X, BAD_V, BAD_OUT = 0, 1, 2, 3


@njit(cache=True, inline="always")
def icnn_forward(theta, I, F, xe, pre, z):
    """ICNN forward pass at xe = x + offset: pre-activations pre[k, i], outputs z[k, i];
    Psi(xe) = z[I[1] - 1, 0]."""
    dim = I[0]
    nk = I[1]
    c = F[0]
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
            z[k, i] = activation_value(s, c)
        nprev = n


@njit(cache=True)
def action_one(theta, I, F, off, x, v, out, pre, z, lam, lam2, xe, h1, h2, Lm):
    """u = -S x - grad Psi(x + off) - D(v) v for one state into out (dim,), with the work
    arrays of :func:`scratch`. Leaves the forward pass in pre, z, the damping factor L in
    Lm and L^T v in h2 (the Cartesian law reads them). Returns a code (module docstring)."""
    dim = I[0]
    nk = I[1]
    nd = I[3]
    nl = I[4]
    eoff = I[5]
    c = F[0]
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
    icnn_forward(theta, I, F, xe, pre, z)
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
            lam[i] = lam[i] * activation_slope(pre[k, i], c)  # now delta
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
def scratch(I):
    """Work arrays of action_one: pre, z, lam, lam2, xe, h1, h2, Lm."""
    nk = I[1]
    w = I[6]
    dim = I[0]
    return (
        np.empty((nk, w)), np.empty((nk, w)), np.empty(w), np.empty(w), np.empty(dim),
        np.empty(w), np.empty(w), np.empty((dim, dim)),
    )


@njit(cache=True)
def action_single(theta, I, F, off, x, v, out):
    """action_one for one state x, v (dim,) into out; returns a code."""
    pre, z, lam, lam2, xe, h1, h2, Lm = scratch(I)
    return action_one(theta, I, F, off, x, v, out, pre, z, lam, lam2, xe, h1, h2, Lm)


@njit(cache=True, nogil=True)  # nogil: rollout threads run members in parallel
def action_population(theta, I, F, off, x, v, out):
    """action_one for P policies x B states: theta (P, n), off (P, dim), x/v/out (P, B, dim).
    Returns the first non-zero code (or 0)."""
    pre, z, lam, lam2, xe, h1, h2, Lm = scratch(I)
    P = x.shape[0]
    B = x.shape[1]
    for p in range(P):
        for b in range(B):
            code = action_one(
                theta[p], I, F, off[p], x[p, b], v[p, b], out[p, b], pre, z, lam, lam2, xe, h1, h2, Lm
            )
            if code != 0:
                return code
    return 0


@njit(cache=True, inline="always")
def potential_value(theta, I, F, x, z, psi0):
    """V_d(x) = Psi(x + off) - psi0 + sum_i 1/2 S_i x_i^2 (J), S = clamp(eta, lo, hi), from
    the outputs z of :func:`icnn_forward` at x + off (the compiled twin of
    ``es_impedance.policy.es_policy.shaped_potential``)."""
    vd = z[I[1] - 1, 0] - psi0
    for i in range(I[0]):
        e = theta[I[5] + i]
        e = F[3] if e < F[3] else (F[4] if e > F[4] else e)
        vd += 0.5 * e * x[i] * x[i]
    return vd


@njit(cache=True)
def shaped_potential_at(theta, I, F, off, psi0, x, pre, z, xe):
    """V_d(x) (J) with the work arrays given (pre, z (layers, width), xe (dim,)); NaN when x
    or the result is not finite."""
    dim = I[0]
    for j in range(dim):
        if not math.isfinite(x[j]):
            return np.nan
        xe[j] = x[j] + off[j]
    icnn_forward(theta, I, F, xe, pre, z)
    vd = potential_value(theta, I, F, x, z, psi0)
    return vd if math.isfinite(vd) else np.nan


@njit(cache=True)
def shaped_potential(theta, I, F, off, psi0, x):
    """V_d(x) = 1/2 x^T S x + Psi(x + off) - psi0 (J), by the same compiled ICNN forward
    pass as the action; NaN when x or the result is not finite."""
    nk = I[1]
    w = I[6]
    return shaped_potential_at(theta, I, F, off, psi0, x, np.empty((nk, w)), np.empty((nk, w)), np.empty(I[0]))


def build_tables(policy) -> tuple[np.ndarray, np.ndarray]:
    """Index and float tables for ``policy`` (an ESPolicy). InvalidInputError when its
    activation names a compiled twin that is not registered."""
    pot = policy.potential_net
    damp = policy.damping_net
    base_p = policy.layout["potential"].offset
    base_d = policy.layout["damping"].offset
    base_e = policy.layout["eta"].offset
    act = pot.activation
    if act.kernel is None:
        number, constant = KERNEL_NONE, 0.0
    else:
        number = registered(act.kernel).number
        constant = activation_kernel(act.kernel).constant_for(act.params)
    ints = [pot.dim, pot.num_layers, number, damp.num_layers, damp.num_lower, base_e]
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
    floats = [constant, damp.eps, damp.d_min, policy.eta_bounds[0], policy.eta_bounds[1]]
    return np.asarray(ints, dtype=np.int64), np.asarray(floats, dtype=np.float64)
