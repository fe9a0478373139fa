"""Compiled steps of the feedback gate (:class:`es_impedance.egm.plausibility.FeedbackGate`):
the band check of a packet's joints and the band update of an accepted packet, one call
each instead of a dozen numpy calls on 7-vectors.

With v the joint speed limits, s the slack v T + m and r = v (t - t0) the reach since the
band's time origin, the band of the accepted packets (q_h, t_h) is

    lo_c - s - r  <=  q  <=  hi_c + s + r,   hi_c = min_h (q_h - v (t_h - t0)),  lo_c = max_h (q_h + v (t_h - t0))

(:func:`band_violation` checks it; :func:`band_commit` folds an accepted packet into
hi_c, lo_c). The numpy reference of both is in the gate's tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["band_violation", "band_commit"]


@njit(cache=True)
def band_violation(q, hi_c, lo_c, speed, slack, elapsed):
    """-1 when every joint of q is inside the band at ``elapsed`` s since the band's time
    origin, else the joint that is farthest outside it (a NaN joint counts as outside)."""
    worst = -1
    excess = 0.0
    for i in range(q.shape[0]):
        r = speed[i] * elapsed
        up = q[i] - (hi_c[i] + slack[i] + r)
        down = (lo_c[i] - slack[i] - r) - q[i]
        e = up if up > down else down
        if not e <= 0.0:  # NaN included
            if worst < 0 or not e <= excess:
                worst = i
                excess = e if e == e else np.inf
    return worst


@njit(cache=True)
def band_commit(q, hi_c, lo_c, speed, elapsed, reference, agree):
    """Fold the accepted joints q at ``elapsed`` s into hi_c, lo_c (in place); returns
    whether q agrees with ``reference`` within ``agree`` (True when ``reference`` is
    empty: no reference to agree with)."""
    ok = True
    n = q.shape[0]
    has_ref = reference.shape[0] == n
    for i in range(n):
        r = speed[i] * elapsed
        a = q[i] - r
        b = q[i] + r
        if a < hi_c[i]:
            hi_c[i] = a
        if b > lo_c[i]:
            lo_c[i] = b
        if has_ref and not abs(q[i] - reference[i]) <= agree[i]:
            ok = False
    return ok
