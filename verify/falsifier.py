"""The domain falsifier: cover the stated domain, then climb each condition's residual.

Hypothesis searches draw states with log-uniform magnitudes, which concentrates them near
the goal and along a few scales; a violation confined to a small region (a non-convex
dimple 20 cm from the goal, a curl term in a 6 cm ball, negative damping in a narrow cone
of velocities) is missed. The falsifier serves every searched condition with one generic
routine, :func:`falsify`, over a parameter vector per sample (a state, a state pair, a
stencil or a segment):

1. **covering**: ``cover`` samples from the check's covering distribution (positions and
   velocities from :class:`verify.search_coverage.BallMixture`: half uniform in the ball,
   half with log-uniform radius, uniformly random directions), the condition's margin
   evaluated at each (>= 0 holds);
2. **local search** (gradient-free): a batched (1+lambda) evolution strategy
   (:func:`local_search`) minimising the margin from the ``refine`` worst covering samples
   and from ``restarts`` fresh random samples, step sizes grown by 1.5 on success and
   shrunk by 0.6 otherwise, parameters projected back into the domain.

What a covering of n samples can miss is stated by :mod:`verify.search_coverage` (the
volume fraction, ball radii and cone angles hit with probability >= 95 %); each searched
check stores that statement in its result's details under "coverage".

Criteria served here (each margin >= 0 passes):

* curvature along e (convexity, :func:`falsify_curvature`): kappa = (V(a + h e) +
  V(a - h e) - 2 V(a)) / h^2 must be >= -(tol + 1e3 eps) (|V(a+he)| + |V(a-he)| + 2 |V(a)|)
  / h^2 (rounding); the margin is kappa plus that allowance, over the median |kappa| of the
  covering (dimensionless), so the local search sees the curvature drop near a dimple long
  before it turns negative;
* gradient continuity (C^1, :func:`falsify_gradient_continuity`): segments [a, a + delta e]
  are covered and the local search climbs their gradient change per length against the
  covering's median (a kink is climbed into: the change per length of a segment across a
  jump grows as the segment shrinks around it). The ``suspects`` segments with the largest
  change per length are bisected ``bisections`` times keeping the half with the larger
  change |grad V(hi) - grad V(lo)|: a C^1 gradient's change shrinks with the segment, a
  jump keeps it. A segment fails when, 2^-bisections shorter, the gradient still changes
  by more than 10 % of its change on the original segment AND (when a certified Lipschitz
  bound L of grad V_d is known: an ESPolicy's curvature bound from its weights) by more
  than L times the final length plus rounding: a C^1 function with Lipschitz constant L is
  judged against L, so a very sharp but smooth activation is no false alarm.

The other checks' margins (minimum_at_goal, damping_positive_definite, action_structure,
passivity) are defined next to their hypothesis searches and passed in as objectives.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .search_coverage import BallMixture

__all__ = ["cover_ball", "local_search", "falsify", "falsify_curvature", "falsify_gradient_continuity", "RHO_MAX",
           "CURVATURE_STEPS", "SEGMENT_LENGTHS"]

EPS = float(np.finfo(np.float64).eps)
RHO_MAX = 0.1
#: stencil lengths h of the curvature covering, as fractions of the workspace (log-uniform)
CURVATURE_STEPS = (1.0 / 3000.0, 1.0 / 5.0)
#: segment lengths of the C^1 covering, as fractions of the workspace (log-uniform)
SEGMENT_LENGTHS = (1.0 / 3000.0, 1.0 / 3.0)
_CHUNK = 16384


def _unit(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    e = rng.standard_normal((n, dim))
    nrm = np.linalg.norm(e, axis=-1, keepdims=True)
    return e / np.where(nrm > 0, nrm, 1.0)


def cover_ball(rng: np.random.Generator, n: int, dim: int, radius: float) -> np.ndarray:
    """n points: the first half uniform in the ball |x| <= radius, the rest with
    log-uniform radius in [1e-3 radius, radius]; uniformly random directions
    (:class:`verify.search_coverage.BallMixture`)."""
    return BallMixture(dim, radius).sample(rng, n)


def clip_ball(x: np.ndarray, radius: float) -> np.ndarray:
    """Rows of x scaled back into the ball |x| <= radius."""
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(n > radius, x * (radius / np.where(n > 0, n, 1.0)), x)


def local_search(objective: Callable[[np.ndarray], np.ndarray], start: np.ndarray, step: np.ndarray,
                 project: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator, iterations: int,
                 population: int = 12) -> tuple[np.ndarray, np.ndarray, int]:
    """Batched (1+lambda)-ES minimising ``objective`` (rows of parameters -> margins) from
    each row of ``start``; ``step`` (same shape) scales the Gaussian perturbations of each
    parameter. Returns (best parameters, their margins, objective rows evaluated)."""
    P = project(start.copy())
    m = _nan_low(objective(P))
    k, p = P.shape
    sig = np.full(k, 0.5)
    evals = k
    for _ in range(max(int(iterations), 0)):
        cand = P[:, None, :] + (sig[:, None, None] * step[:, None, :]) * rng.standard_normal((k, population, p))
        cand = project(cand.reshape(-1, p))
        mc = _nan_low(objective(cand)).reshape(k, population)
        evals += k * population
        j = np.argmin(mc, axis=1)
        best = mc[np.arange(k), j]
        better = best < m
        P = np.where(better[:, None], cand.reshape(k, population, p)[np.arange(k), j], P)
        m = np.where(better, best, m)
        sig = np.clip(np.where(better, sig * 1.5, sig * 0.6), 1e-6, 4.0)
    return P, m, evals


def _nan_low(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64).ravel()
    return np.where(np.isnan(m), -np.inf, m)


def falsify(objective: Callable[[np.ndarray], np.ndarray], sample: Callable[[np.random.Generator, int], np.ndarray],
            project: Callable[[np.ndarray], np.ndarray], step: Callable[[np.ndarray], np.ndarray],
            rng: np.random.Generator, *, cover: int, refine: int = 0, restarts: int = 0, iterations: int = 0,
            population: int = 12, keep: int = 1) -> dict:
    """Minimise ``objective`` (rows of parameters -> margins, >= 0 holds) over a covering
    of ``cover`` rows from ``sample(rng, n)`` and a local search (:func:`local_search`,
    ``iterations`` steps) from the ``refine`` worst covering rows and from ``restarts``
    fresh samples; ``step(P)`` gives each row's perturbation scales and ``project`` keeps
    rows in the domain.

    Returns {"margin": the lowest margin, "params": its row, "phase": "cover" / "refine" /
    "restart", "top_params" / "top_margins": the ``keep`` lowest rows (covering and local
    search together, lowest first), "covered", "refined", "restarts", "objective_rows"}.
    NaN margins count as -inf (a violation)."""
    n = max(int(cover), 1)
    P = sample(rng, n)
    m = np.concatenate([_nan_low(objective(P[i:i + _CHUNK])) for i in range(0, n, _CHUNK)])
    rows = n
    phases = np.zeros(n, dtype=np.int8)
    worst = np.argsort(m, kind="stable")[:max(int(refine), 0)]
    fresh = sample(rng, max(int(restarts), 0)) if restarts > 0 else P[:0]
    starts = np.concatenate([P[worst], fresh])
    allP, allm = P, m
    if starts.shape[0] and iterations > 0:
        Q, mq, ev = local_search(objective, starts, step(starts), project, rng, iterations, population)
        rows += ev
        allP = np.concatenate([P, Q])
        allm = np.concatenate([m, mq])
        phases = np.concatenate([phases, np.full(worst.size, 1, np.int8), np.full(fresh.shape[0], 2, np.int8)])
    order = np.argsort(allm, kind="stable")[:max(int(keep), 1)]
    j = int(order[0])
    return {"margin": float(allm[j]), "params": allP[j], "phase": ("cover", "refine", "restart")[int(phases[j])],
            "top_params": allP[order], "top_margins": allm[order], "covered": n, "refined": int(worst.size),
            "restarts": int(fresh.shape[0]), "objective_rows": int(rows)}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, n: int) -> np.ndarray:
    return lo * (hi / lo) ** rng.uniform(0.0, 1.0, n)


def falsify_curvature(V: Callable[[np.ndarray], np.ndarray], dim: int, radius: float, n: int, refine: int,
                      steps: int, rng: np.random.Generator, tol: float = 1e-9, restarts: int = 0) -> dict:
    """Covering + local search for negative curvature of V along directions (see the
    module docstring). Parameters per sample: position a (|a| <= radius), direction e,
    log stencil length h in [radius/3000, radius/5] (covering; the local search may go
    from radius/30000 to radius/2). Returns {"margin", "counterexample", "evaluations"
    (calls of V), "covered", "refined", "restarts", "kappa_ref"}."""
    n = max(int(n), 2)
    mix = BallMixture(dim, radius)
    h_lo, h_hi = radius * CURVATURE_STEPS[0], radius * CURVATURE_STEPS[1]
    calls = [0]

    def kappa(a, e, h):
        m = a.shape[0]
        Vs = V(np.concatenate([a + h[:, None] * e, a - h[:, None] * e, a]))
        calls[0] += 3 * m
        vp, vm, v0 = Vs[:m], Vs[m:2 * m], Vs[2 * m:]
        with np.errstate(over="ignore", invalid="ignore"):
            k = (vp + vm - 2.0 * v0) / (h * h)
            allow = (tol + 1e3 * EPS) * (np.abs(vp) + np.abs(vm) + 2.0 * np.abs(v0)) / (h * h)
        return k, allow, (vp, vm, v0)

    def unpack(P):
        ee = P[:, dim:2 * dim]
        ee = ee / np.maximum(np.linalg.norm(ee, axis=-1, keepdims=True), 1e-300)
        return P[:, :dim], ee, np.exp(P[:, -1])

    def sample(g, k):
        return np.concatenate([mix.sample(g, k), _unit(g, k, dim), np.log(_log_uniform(g, h_lo, h_hi, k))[:, None]],
                              axis=1)

    # the reference curvature: median |kappa| of a first covering slice (so the margin is
    # dimensionless and the same function for the covering and the local search)
    ref_rng = np.random.default_rng(rng.integers(1 << 62))
    probe_rows = sample(ref_rng, min(n, 2048))
    k0, _, _ = kappa(*unpack(probe_rows))
    k_ref = float(np.median(np.abs(k0[np.isfinite(k0)]))) if np.isfinite(k0).any() else 1.0
    if not (k_ref > 0 and math.isfinite(k_ref)):
        k_ref = float(np.max(np.abs(k0[np.isfinite(k0)]), initial=0.0)) or 1.0

    def objective(P):
        kk, al, _ = kappa(*unpack(P))
        return (kk + al) / k_ref

    lo_h, hi_h = math.log(radius / 30000.0), math.log(radius / 2.0)

    def project(P):
        P = P.copy()
        P[:, :dim] = clip_ball(P[:, :dim], radius)
        P[:, -1] = np.clip(P[:, -1], lo_h, hi_h)
        return P

    def step(P):
        h = np.exp(P[:, -1])[:, None]
        return np.concatenate([np.repeat(h, dim, 1), np.full((P.shape[0], dim), 0.5), np.full((P.shape[0], 1), 0.5)],
                              axis=1)

    fz = falsify(objective, sample, project, step, rng, cover=n, refine=refine, restarts=restarts,
                 iterations=steps)
    aa, ee, hh = unpack(fz["params"][None])
    kk, al, (vp, vm, v0) = kappa(aa, ee, hh)
    ce = {"x": aa[0], "direction": ee[0], "step_m": float(hh[0]), "phase": fz["phase"],
          "curvature_N_per_m": float(kk[0]), "rounding_allowance": float(al[0]), "V(x+he)": float(vp[0]),
          "V(x-he)": float(vm[0]), "V(x)": float(v0[0]), "|x|_m": float(np.linalg.norm(aa[0]))}
    return {"margin": fz["margin"], "counterexample": ce, "evaluations": calls[0], "covered": n,
            "refined": fz["refined"], "restarts": fz["restarts"], "kappa_ref": k_ref,
            "stencil_range_m": [h_lo, h_hi]}


def falsify_gradient_continuity(G: Callable[[np.ndarray], np.ndarray], dim: int, radius: float, n: int,
                                bisections: int, rng: np.random.Generator, suspects: int = 64, *,
                                lipschitz: float | None = None, refine: int = 0, restarts: int = 0,
                                steps: int = 0) -> dict:
    """Segment covering, local search and bisection for gradient jumps (see the module
    docstring). ``lipschitz``: a certified Lipschitz constant of G (N/m) or None (black
    box). Returns {"margin", "counterexample", "evaluations" (calls of G), "segments",
    "lipschitz_estimate", "lipschitz_certified", "bisected", "segment_range_m",
    "mean_segment_m"}."""
    n = max(int(n), 2)
    mix = BallMixture(dim, radius)
    d_lo, d_hi = radius * SEGMENT_LENGTHS[0], radius * SEGMENT_LENGTHS[1]
    calls = [0]

    def ends(P):
        e = P[:, dim:2 * dim]
        e = e / np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-300)
        delta = np.exp(P[:, -1])
        return P[:, :dim], P[:, :dim] + delta[:, None] * e, delta

    def change(P):
        a, b, delta = ends(P)
        m = a.shape[0]
        Gab = G(np.concatenate([a, b]))
        calls[0] += 2 * m
        ga, gb = Gab[:m], Gab[m:]
        dg = np.linalg.norm(gb - ga, axis=-1)
        noise = 1e3 * EPS * (np.linalg.norm(ga, axis=-1) + np.linalg.norm(gb, axis=-1))
        return dg, noise, delta

    def sample(g, k):
        return np.concatenate([mix.sample(g, k), _unit(g, k, dim), np.log(_log_uniform(g, d_lo, d_hi, k))[:, None]],
                              axis=1)

    ref_rng = np.random.default_rng(rng.integers(1 << 62))
    dg0, _, de0 = change(sample(ref_rng, min(n, 2048)))
    slope0 = dg0 / de0
    L = float(np.median(slope0))
    if not (L > 0 and math.isfinite(L)):
        L = float(np.max(slope0, initial=0.0)) or 1.0

    def objective(P):  # minus the excess gradient change per length (a jump: large)
        dg, noise, delta = change(P)
        return -np.where(dg > 1e3 * noise, dg / (L * delta), 0.0)

    lo_d, hi_d = math.log(radius * 1e-6), math.log(d_hi)

    def project(P):
        P = P.copy()
        P[:, :dim] = clip_ball(P[:, :dim], radius)
        P[:, -1] = np.clip(P[:, -1], lo_d, hi_d)
        return P

    def step(P):
        d = np.exp(P[:, -1])[:, None]
        return np.concatenate([np.repeat(d, dim, 1), np.full((P.shape[0], dim), 0.3), np.full((P.shape[0], 1), 0.7)],
                              axis=1)

    fz = falsify(objective, sample, project, step, rng, cover=n, refine=refine, restarts=restarts,
                 iterations=steps, keep=max(int(suspects), 1))
    out = {"segments": n, "lipschitz_estimate": L, "lipschitz_certified": lipschitz,
           "segment_range_m": [d_lo, d_hi], "mean_segment_m": (d_hi - d_lo) / math.log(d_hi / d_lo),
           "refined": fz["refined"], "restarts": fz["restarts"]}
    pick = fz["top_params"][fz["top_margins"] < 0]
    if pick.shape[0] == 0:
        out.update({"margin": 1.0, "counterexample": None, "evaluations": calls[0], "bisected": 0})
        return out
    lo, hi, delta0 = ends(pick)
    Glh = G(np.concatenate([lo, hi]))
    calls[0] += 2 * lo.shape[0]
    k = lo.shape[0]
    glo, ghi = Glh[:k], Glh[k:]
    d0 = np.linalg.norm(ghi - glo, axis=-1)
    for _ in range(max(int(bisections), 0)):
        # a segment at the floating-point resolution of its position is not halved further
        live = np.linalg.norm(hi - lo, axis=-1) > 64.0 * EPS * np.maximum(
            np.linalg.norm(lo, axis=-1), np.linalg.norm(hi, axis=-1))
        if not live.any():
            break
        mid = 0.5 * (lo + hi)
        gm = G(mid)
        calls[0] += k
        left = np.linalg.norm(gm - glo, axis=-1) >= np.linalg.norm(ghi - gm, axis=-1)
        go_left = (live & left)[:, None]
        go_right = (live & ~left)[:, None]
        hi = np.where(go_left, mid, hi)
        ghi = np.where(go_left, gm, ghi)
        lo = np.where(go_right, mid, lo)
        glo = np.where(go_right, gm, glo)
    d_fin = np.linalg.norm(ghi - glo, axis=-1)
    seg = np.linalg.norm(hi - lo, axis=-1)
    noise_fin = 1e3 * EPS * (np.linalg.norm(glo, axis=-1) + np.linalg.norm(ghi, axis=-1))
    excess = np.maximum(d_fin - noise_fin, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(d0 > 0, excess / d0, 0.0)
    margins = 1.0 - rho / RHO_MAX
    if lipschitz is not None and math.isfinite(lipschitz):
        # a C^1 gradient with Lipschitz constant L changes by at most L |hi - lo|: within
        # that (and rounding) the segment is consistent with the certified bound
        allowed = lipschitz * seg * (1.0 + 1e-6)
        beyond = np.maximum(excess - allowed, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho_l = np.where(d0 > 0, beyond / d0, 0.0)
        margins = np.maximum(margins, 1.0 - rho_l / RHO_MAX)
    j = int(np.argmin(margins))
    ce = {"x": 0.5 * (lo[j] + hi[j]), "segment_m": float(seg[j]), "gradient_change_N": float(d_fin[j]),
          "initial_segment_m": float(delta0[j]), "initial_gradient_change_N": float(d0[j]), "ratio": float(rho[j]),
          "grad_lo": glo[j], "grad_hi": ghi[j]}
    if lipschitz is not None:
        ce["lipschitz_allowance_N"] = float(lipschitz * seg[j])
    out.update({"margin": float(margins[j]), "counterexample": ce, "evaluations": calls[0], "bisected": int(k)})
    return out
