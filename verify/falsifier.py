"""The falsifier: cover the whole stated domain, then refine from the worst samples.

Hypothesis searches draw states with log-uniform magnitudes, which concentrates them near
the goal and along a few scales; a violation confined to a small region (a 5 cm
non-convex dimple 20 cm from the goal, a 15 cm one 1.2 m away) is missed. The falsifier
adds, for the checks it serves:

1. a covering of the domain |x| <= R: half the samples uniform in the ball (volume
   coverage), half with log-uniform radius in [1e-3 R, R] (the goal's neighbourhood at
   every scale), each with a uniformly random direction e and a stencil length h
   log-uniform in [R/300, R/5];
2. a local search from the ``refine`` worst samples: a batched (1+lambda) evolution
   strategy over the sample's parameters (position, direction, stencil length), step size
   grown by 1.5 on success and shrunk by 0.6 otherwise, positions kept inside the domain.

Criteria (each margin >= 0 passes):

* curvature along e (convexity): kappa = (V(a + h e) + V(a - h e) - 2 V(a)) / h^2 must be
  >= -(tol + 1e3 eps) (|V(a+he)| + |V(a-he)| + 2 |V(a)|) / h^2 (rounding); the margin is
  kappa plus that allowance, over the median |kappa| of the covering (dimensionless), so
  the local search sees the curvature drop near a dimple long before it turns negative;
* gradient continuity (C^1): for segments [a, a + delta e] with the largest gradient change
  per length (against the median of the covering: the Lipschitz estimate), bisect
  ``bisections`` times keeping the half with the larger change |grad V(hi) - grad V(lo)|.
  A C^1 gradient's change shrinks with the segment (Lipschitz: by 2 per bisection); a jump
  keeps it. Margin 1 - rho / 0.1 with rho the final change (less rounding) over the
  initial one: it fails when, on a segment 2^-bisections shorter, the gradient still
  changes by more than 10% of its change on the original segment.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["cover_ball", "local_search", "falsify_curvature", "falsify_gradient_continuity", "RHO_MAX"]

EPS = float(np.finfo(np.float64).eps)
RHO_MAX = 0.1


def _unit(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    e = rng.standard_normal((n, dim))
    nrm = np.linalg.norm(e, axis=-1, keepdims=True)
    return e / np.where(nrm > 0, nrm, 1.0)


def cover_ball(rng: np.random.Generator, n: int, dim: int, radius: float) -> np.ndarray:
    """n points: the first half uniform in the ball |x| <= radius, the rest with
    log-uniform radius in [1e-3 radius, radius]; uniformly random directions."""
    n_u = n // 2
    r_u = radius * rng.uniform(0.0, 1.0, n_u) ** (1.0 / dim)
    r_l = radius * 10.0 ** rng.uniform(-3.0, 0.0, n - n_u)
    return _unit(rng, n, dim) * np.concatenate([r_u, r_l])[:, None]


def _clip_ball(x: np.ndarray, radius: float) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(n > radius, x * (radius / np.where(n > 0, n, 1.0)), x)


def local_search(objective: Callable[[np.ndarray], np.ndarray], start: np.ndarray, step: np.ndarray,
                 project: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator, iterations: int,
                 population: int = 12) -> tuple[np.ndarray, np.ndarray, int]:
    """Batched (1+lambda)-ES minimising ``objective`` (rows of parameters -> margins) from
    each row of ``start``; ``step`` (same shape) scales the Gaussian perturbations of each
    parameter. Returns (best parameters, their margins, evaluations)."""
    P = project(start.copy())
    m = objective(P)
    k, p = P.shape
    sig = np.full(k, 0.5)
    evals = k
    for _ in range(max(int(iterations), 0)):
        cand = P[:, None, :] + (sig[:, None, None] * step[:, None, :]) * rng.standard_normal((k, population, p))
        cand = project(cand.reshape(-1, p))
        mc = objective(cand).reshape(k, population)
        evals += k * population
        j = np.argmin(mc, axis=1)
        best = mc[np.arange(k), j]
        better = best < m
        P = np.where(better[:, None], cand.reshape(k, population, p)[np.arange(k), j], P)
        m = np.where(better, best, m)
        sig = np.clip(np.where(better, sig * 1.5, sig * 0.6), 1e-6, 4.0)
    return P, m, evals


def falsify_curvature(V: Callable[[np.ndarray], np.ndarray], dim: int, radius: float, n: int, refine: int,
                      steps: int, rng: np.random.Generator, tol: float = 1e-9) -> dict:
    """Covering + refinement for negative curvature of V along directions (see module
    docstring). Returns {"margin", "counterexample", "evaluations", "covered", "refined",
    "kappa_ref"}."""
    n = max(int(n), 2)
    a = cover_ball(rng, n, dim, radius)
    e = _unit(rng, n, dim)
    h = radius * 10.0 ** rng.uniform(math.log10(1 / 300), math.log10(1 / 5), n)

    def kappa(a, e, h):
        m = a.shape[0]
        Vs = V(np.concatenate([a + h[:, None] * e, a - h[:, None] * e, a]))
        vp, vm, v0 = Vs[:m], Vs[m:2 * m], Vs[2 * m:]
        k = (vp + vm - 2.0 * v0) / (h * h)
        allow = (tol + 1e3 * EPS) * (np.abs(vp) + np.abs(vm) + 2.0 * np.abs(v0)) / (h * h)
        return k, allow, (vp, vm, v0)

    k, allow, _ = kappa(a, e, h)
    evals = 3 * n
    k_ref = float(np.median(np.abs(k)))
    if not (k_ref > 0 and math.isfinite(k_ref)):
        k_ref = float(np.max(np.abs(k))) or 1.0
    margin = (k + allow) / k_ref

    def unpack(P):
        aa = P[:, :dim]
        ee = P[:, dim:2 * dim]
        ee = ee / np.maximum(np.linalg.norm(ee, axis=-1, keepdims=True), 1e-300)
        hh = np.exp(P[:, -1])
        return aa, ee, hh

    def objective(P):
        aa, ee, hh = unpack(P)
        kk, al, _ = kappa(aa, ee, hh)
        return (kk + al) / k_ref

    lo_h, hi_h = math.log(radius / 3000.0), math.log(radius / 2.0)

    def project(P):
        P = P.copy()
        P[:, :dim] = _clip_ball(P[:, :dim], radius)
        P[:, -1] = np.clip(P[:, -1], lo_h, hi_h)
        return P

    worst = np.argsort(margin)[:max(int(refine), 0)]
    best_i = int(np.argmin(margin))
    out_m = float(margin[best_i])
    ce = {"x": a[best_i], "direction": e[best_i], "step_m": float(h[best_i]), "phase": "cover"}
    refined = 0
    if worst.size and steps > 0:
        start = np.concatenate([a[worst], e[worst], np.log(h[worst])[:, None]], axis=1)
        step = np.concatenate([np.repeat(h[worst][:, None], dim, 1), np.full((worst.size, dim), 0.5),
                               np.full((worst.size, 1), 0.5)], axis=1)
        P, m, ev = local_search(lambda Q: objective(Q), start, step, project, rng, steps)
        evals += 3 * ev
        refined = int(worst.size)
        j = int(np.argmin(m))
        if m[j] < out_m:
            aa, ee, hh = unpack(P[j:j + 1])
            out_m = float(m[j])
            ce = {"x": aa[0], "direction": ee[0], "step_m": float(hh[0]), "phase": "refine"}
    aa = np.asarray(ce["x"])[None]
    ee = np.asarray(ce["direction"])[None]
    kk, al, (vp, vm, v0) = kappa(aa, ee, np.array([ce["step_m"]]))
    evals += 3
    ce.update({"curvature_N_per_m": float(kk[0]), "rounding_allowance": float(al[0]), "V(x+he)": float(vp[0]),
               "V(x-he)": float(vm[0]), "V(x)": float(v0[0]), "|x|_m": float(np.linalg.norm(aa[0]))})
    return {"margin": out_m, "counterexample": ce, "evaluations": evals, "covered": n, "refined": refined,
            "kappa_ref": k_ref}


def falsify_gradient_continuity(G: Callable[[np.ndarray], np.ndarray], dim: int, radius: float, n: int,
                                bisections: int, rng: np.random.Generator, suspects: int = 64) -> dict:
    """Segment covering + bisection for gradient jumps (see module docstring). Returns
    {"margin", "counterexample", "evaluations", "segments", "lipschitz_estimate"}."""
    n = max(int(n), 2)
    a = cover_ball(rng, n, dim, radius)
    e = _unit(rng, n, dim)
    delta = radius * 10.0 ** rng.uniform(math.log10(1 / 3000), math.log10(1 / 30), n)
    b = a + delta[:, None] * e
    Gab = G(np.concatenate([a, b]))
    ga, gb = Gab[:n], Gab[n:]
    evals = 2 * n
    dg = np.linalg.norm(gb - ga, axis=-1)
    noise = 1e3 * EPS * (np.linalg.norm(ga, axis=-1) + np.linalg.norm(gb, axis=-1))
    slope = dg / delta
    L = float(np.median(slope))
    if not (L > 0 and math.isfinite(L)):
        L = float(np.max(slope)) or 1.0
    score = np.where(dg > 1e3 * noise, slope / L, -np.inf)
    pick = np.argsort(-score)[:max(int(suspects), 1)]
    pick = pick[np.isfinite(score[pick])]
    if pick.size == 0:
        return {"margin": 1.0, "counterexample": None, "evaluations": evals, "segments": n, "lipschitz_estimate": L,
                "bisected": 0}
    lo, hi, glo, ghi = a[pick].copy(), b[pick].copy(), ga[pick].copy(), gb[pick].copy()
    d0 = dg[pick]
    for _ in range(max(int(bisections), 0)):
        mid = 0.5 * (lo + hi)
        gm = G(mid)
        evals += mid.shape[0]
        left = np.linalg.norm(gm - glo, axis=-1) >= np.linalg.norm(ghi - gm, axis=-1)
        hi = np.where(left[:, None], mid, hi)
        ghi = np.where(left[:, None], gm, ghi)
        lo = np.where(left[:, None], lo, mid)
        glo = np.where(left[:, None], glo, gm)
    d_fin = np.linalg.norm(ghi - glo, axis=-1)
    noise_fin = 1e3 * EPS * (np.linalg.norm(glo, axis=-1) + np.linalg.norm(ghi, axis=-1))
    rho = np.maximum(d_fin - noise_fin, 0.0) / d0
    margins = 1.0 - rho / RHO_MAX
    j = int(np.argmin(margins))
    ce = {"x": 0.5 * (lo[j] + hi[j]), "segment_m": float(np.linalg.norm(hi[j] - lo[j])),
          "gradient_change_N": float(d_fin[j]), "initial_segment_m": float(delta[pick[j]]),
          "initial_gradient_change_N": float(d0[j]), "ratio": float(rho[j]),
          "grad_lo": glo[j], "grad_hi": ghi[j]}
    return {"margin": float(margins[j]), "counterexample": ce, "evaluations": evals, "segments": n,
            "lipschitz_estimate": L, "bisected": int(pick.size)}
