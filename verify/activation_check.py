"""An Activation's declared facts against its behaviour (see verify.search)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from . import strategies as vst
from .results import CheckResult
from .registry import check_seed
from .search import EPS, PolicyEvaluationError, Tracker, check_result, guarded, run_search, safe_ratio

__all__ = ['check_activation', 'Y_MAX']

#: largest |pre-activation| the check probes: every probe, its finite-difference stencils
#: and their squares stay finite (a g(y) = y^2 / (2 d) piece overflows beyond ~1.3e154),
#: so a huge smoothing parameter is checked, not overflowed
Y_MAX = 1e150


# ============================================================================ activation facts
_ACTIVATION_MEANING = (
    "min over sampled pre-activations y of normalised slacks of the declared facts "
    "(value/slope at zero, g' and g'' against finite differences, convexity, "
    "monotonicity, slope and curvature bounds), each >= 0 when the declaration holds"
)


def check_activation(activation: Any, *, seed: int = 0, examples: int = 20, batch: int = 256) -> CheckResult:
    """Check an Activation's declared facts against its behaviour: g(0) and g'(0) equal
    the declared values; g' and g'' agree with finite differences of g and g' (best of
    central/one-sided differences at several steps, so kinks of g'' are allowed); if
    declared convex: g'' >= 0, midpoint and first-order inequalities; if declared
    nondecreasing: g' >= 0 and g increasing on sorted samples; |g'| <= slope_bound and
    g'' <= curvature_bound where declared."""
    t0 = time.perf_counter()
    tol = 1e-9
    tr = Tracker()
    evals = [0]
    act = activation

    def call(fn, y):
        evals[0] += y.size
        try:
            with np.errstate(over="ignore", under="ignore"):  # a branch np.where discards may overflow
                out = np.asarray(fn(y), dtype=np.float64)
        except Exception as exc:  # noqa: BLE001
            raise PolicyEvaluationError(f"activation {act.name!r} raised {type(exc).__name__}: {exc}") from exc
        if out.shape != y.shape or not np.isfinite(out).all():
            raise PolicyEvaluationError(f"activation {act.name!r}: malformed or non-finite output")
        return out

    def evaluate(y: np.ndarray) -> float:
        y = np.sort(y)
        g, dg, d2 = call(act.g, y), call(act.dg, y), call(act.d2g, y)
        worst = math.inf

        def at(i, **kw):
            return {"y": float(y[i]), "g": float(g[i]), "g'": float(dg[i]), "g''": float(d2[i]), **kw}

        # derivatives against finite differences (best of several steps and stencils).
        # Allowances: relative 1e-6, rounding, and the truncation bound of a C^1 function
        # (the variation of the derivative over the stencil), so kinks of g'' are allowed.
        steps = (np.abs(y) + 1e-6)[:, None] * 10.0 ** -np.arange(2.0, 10.0, 2.0)[None]
        Y = np.concatenate([(y[:, None] + steps).ravel(), (y[:, None] - steps).ravel()])
        GY, DY, CY = call(act.g, Y), call(act.dg, Y), call(act.d2g, Y)
        n = steps.size
        gp, gm = GY[:n].reshape(steps.shape), GY[n:].reshape(steps.shape)
        dp, dm = DY[:n].reshape(steps.shape), DY[n:].reshape(steps.shape)
        cp, cm = CY[:n].reshape(steps.shape), CY[n:].reshape(steps.shape)
        slope_scale = max(float(np.max(np.abs(dg))), float(np.max(np.abs(DY))), 1e-300)
        curv_scale = max(float(np.max(np.abs(d2))), float(np.max(np.abs(CY))), 1e-300)
        fd1 = (gp - gm) / (2 * steps)
        trunc1 = np.maximum(np.abs(dp - dg[:, None]), np.abs(dm - dg[:, None]))
        allow1 = (1e-6 * (np.abs(dg)[:, None] + np.abs(fd1)) + trunc1
                  + 1e3 * EPS * (np.abs(gp) + np.abs(gm)) / steps + 1e-12 * slope_scale)
        s1 = np.max(1.0 - safe_ratio(np.abs(fd1 - dg[:, None]), allow1), axis=-1)
        worst = min(worst, tr.offer("slope_matches_finite_differences", s1, lambda i: at(i)))
        cands = np.stack([(dp - dm) / (2 * steps), (dp - dg[:, None]) / steps, (dg[:, None] - dm) / steps])
        trunc2 = np.maximum(np.abs(cp - d2[:, None]), np.abs(cm - d2[:, None]))[None]
        allow2 = (1e-6 * (np.abs(d2)[None, :, None] + np.abs(cands)) + trunc2
                  + 1e3 * EPS * (np.abs(dp) + np.abs(dm) + np.abs(dg)[:, None])[None] / steps[None] + 1e-12 * curv_scale)
        s2 = np.max(1.0 - safe_ratio(np.abs(cands - d2[None, :, None]), allow2), axis=(0, 2))
        worst = min(worst, tr.offer("curvature_matches_finite_differences", s2, lambda i: at(i)))
        # absolute floor relative to the activation's own magnitude at |y| = 1 (so that
        # e.g. a derivative of 0 where the true one is 1e-209 is not a violation)
        floor = 1e-12 * unit_scale
        if act.convex:
            worst = min(worst, tr.offer("convex_curvature", safe_ratio(d2, np.abs(d2) + np.abs(dg) / (np.abs(y) + 1e-300)) + tol, lambda i: at(i)))
            a, b = y[:-1], y[1:][::-1]
            m = 0.5 * (a + b)
            ga, gb, gm_ = call(act.g, a), call(act.g, b), call(act.g, m)
            sc = np.abs(ga) + np.abs(gb) + 2 * np.abs(gm_) + floor / tol
            worst = min(worst, tr.offer("convex_midpoint", safe_ratio(0.5 * (ga + gb) - gm_, sc) + tol, lambda i: at(i, pair=[float(a[i]), float(b[i])])))
            dga = call(act.dg, a)
            fo = gb - ga - dga * (b - a)
            sc = np.abs(ga) + np.abs(gb) + np.abs(dga * (b - a)) + floor / tol
            worst = min(worst, tr.offer("convex_first_order", safe_ratio(fo, sc) + tol, lambda i: at(i, pair=[float(a[i]), float(b[i])])))
        if act.nondecreasing:
            worst = min(worst, tr.offer("nondecreasing_slope", safe_ratio(dg, np.abs(dg) + np.abs(g) / (np.abs(y) + 1e-300)) + tol, lambda i: at(i)))
            inc = np.diff(g)
            sc = np.abs(g[1:]) + np.abs(g[:-1]) + floor / tol
            worst = min(worst, tr.offer("nondecreasing_values", safe_ratio(inc, sc) + tol, lambda i: at(i + 1, previous=float(y[i]))))
        if act.slope_bound is not None:
            worst = min(worst, tr.offer("slope_bound", safe_ratio(act.slope_bound * (1 + tol) - np.abs(dg), abs(act.slope_bound) + np.abs(dg)), lambda i: at(i, bound=act.slope_bound)))
        if act.curvature_bound is not None:
            worst = min(worst, tr.offer("curvature_bound", safe_ratio(act.curvature_bound * (1 + tol) - d2, abs(act.curvature_bound) + np.abs(d2)), lambda i: at(i, bound=act.curvature_bound)))
        return worst

    unit = np.array([-1.0, 1.0])
    unit_scale = 0.0

    def zero():
        nonlocal unit_scale
        unit_scale = float(np.max(np.abs(call(act.g, unit))) + np.max(np.abs(call(act.dg, unit))))
        z = np.zeros(1)
        g0, d0 = float(call(act.g, z)[0]), float(call(act.dg, z)[0])
        tr.offer("value_at_zero", np.array([tol - abs(g0 - act.value_at_zero) / (1.0 + abs(act.value_at_zero))]),
                 lambda i: {"y": 0.0, "g(0)": g0, "declared": act.value_at_zero})
        tr.offer("slope_at_zero", np.array([tol - abs(d0 - act.slope_at_zero) / (1.0 + abs(act.slope_at_zero))]),
                 lambda i: {"y": 0.0, "g'(0)": d0, "declared": act.slope_at_zero})
        d = float(act.params.get("smoothing", 1.0))
        near = d * np.array([0.25, 0.5, 1.0, 2.0])
        near = near[np.isfinite(near) & (near <= Y_MAX)]  # a smoothing of 1e200 is probed up to Y_MAX only
        grid = np.concatenate([[0.0], near, 10.0 ** np.arange(-10.0, 5.0)])
        evaluate(np.concatenate([grid, -grid[1:]]))

    guarded(tr, zero)
    run_search(vst.states(1, batch, 1e-10, 1e4, include_zero=True).map(lambda a: a[:, 0]), evaluate, examples, check_seed(seed, "activation"), tr)

    declared = {"convex": act.convex, "nondecreasing": act.nondecreasing, "value_at_zero": act.value_at_zero,
                "slope_at_zero": act.slope_at_zero, "slope_bound": act.slope_bound, "curvature_bound": act.curvature_bound}
    return check_result("activation", tr, None, tol, _ACTIVATION_MEANING, t0, {"activation": act.name, "declared": declared},
                   evaluations=evals[0])

