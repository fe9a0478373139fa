"""Compiled (numba) substep of admittance mode's virtual arm (:mod:`es_impedance.egm.admittance`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
