"""Checks of the shaped potential V_d: convexity, minimum at the goal, radial unboundedness
(see verify.search for the probe, margins and tolerances)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st

from . import strategies as vst
from .results import CheckResult
from .registry import check_seed
from .search import TOLERANCES, CheckRun, guarded, row_list, row_norms, run_search, safe_ratio

__all__ = ['check_convexity', 'check_minimum_at_goal', 'check_radial_unboundedness', 'positivity_margin']


# ============================================================================ convexity
_CONVEXITY_MEANING = (
    "min over pairs (a, b) of the convexity slack / E + tol, for the midpoint "
    "((V(a)+V(b))/2 - V((a+b)/2)) and first-order (V(b) - V(a) - grad V(a).(b-a)) "
    "inequalities, E the energy-noise scale (J/J, dimensionless); and of "
    "lambda_min(Hess V_d)/||Hess V_d|| + tol where a Hessian exists"
)


def check_convexity(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 40,
    batch: int = 64,
    length_scale: float = 1.0,
) -> CheckResult:
    """Convexity of V_d: midpoint and first-order conditions on pairs of states (near
    pairs at separations down to 1e-8, far pairs up to 1e4 length_scale) and, where
    ``potential_hessian`` exists, its smallest eigenvalue."""
    tol, tol_h = TOLERANCES["convexity"], TOLERANCES["hessian_psd"]
    run = CheckRun(policy, "convexity", _CONVEXITY_MEANING, tol)
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim

    def body(sample) -> float:
        a, b = sample
        m = 0.5 * (a + b)
        X = np.concatenate([a, b, m])
        V = probe.V(X)
        G = probe.G(X)
        E = probe.energy_scale(X, V, G)
        n = a.shape[0]
        Va, Vb, Vm = V[:n], V[n : 2 * n], V[2 * n :]
        Ga, Gb = G[:n], G[n : 2 * n]
        Ea, Eb, Em = E[:n], E[n : 2 * n], E[2 * n :]
        d = b - a
        nd = row_norms(d)

        def pair(kind, extra=None):
            def describe(i):
                out = {"test": kind, "a": row_list(a, i), "b": row_list(b, i), "V(a)": float(Va[i]),
                       "V(b)": float(Vb[i]), "V(mid)": float(Vm[i])}
                if extra is not None:
                    out.update({k: float(v[i]) for k, v in extra.items()})
                return out
            return describe

        mid = 0.5 * (Va + Vb) - Vm
        worst = tr.offer("midpoint", safe_ratio(mid, 0.5 * (Ea + Eb) + Em) + tol, pair("midpoint", {"slack": mid}))
        fo1 = Vb - Va - np.sum(Ga * d, axis=-1)
        worst = min(worst, tr.offer("first_order", safe_ratio(fo1, Ea + Eb + row_norms(Ga) * nd) + tol, pair("first_order(a)", {"slack": fo1})))
        fo2 = Va - Vb + np.sum(Gb * d, axis=-1)
        worst = min(worst, tr.offer("first_order", safe_ratio(fo2, Ea + Eb + row_norms(Gb) * nd) + tol, pair("first_order(b)", {"slack": fo2})))
        if probe.has_hessian:
            Xh = np.concatenate([a, m])
            H = probe.H(Xh)
            lam = np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, -1, -2)))
            size = np.max(np.abs(lam), axis=-1)
            worst = min(worst, tr.offer(
                "hessian_psd", safe_ratio(lam[:, 0], size) + tol_h,
                lambda i: {"test": "hessian_psd", "x": row_list(Xh, i), "lambda_min": float(lam[i, 0]),
                           "lambda_max": float(lam[i, -1])},
            ))
        return worst

    strat = vst.state_pairs(dim, batch, 1e-6 * length_scale, 1e4 * length_scale, 1e-8 * length_scale)
    run_search(strat, body, examples, check_seed(seed, "convexity"), tr)
    return run.result({"has_hessian": probe.has_hessian})


# ============================================================================ minimum at goal
_MINIMUM_MEANING = (
    "min of: tol - |V_d(0)|/E_ref (E_ref: energy scale at radius length_scale); "
    "max(1 - delta/(tol_x length_scale), 1 - |grad V_d(0)|/(tol_f F_ref)) with delta = "
    "|grad V_d(0)|/curvature the minimiser offset implied by the gradient at the goal (m/m) and "
    "F_ref the largest |grad V_d| at radius length_scale (a flat potential's re-centring leaves a "
    "residual force at solver accuracy); and, at sampled x != 0, "
    "(V_d(x) + |grad V_d(0)| |x|)/E(x) + tol (strictly V_d(x) > 0 for |x| >= 1e-3 length_scale)"
)


def positivity_margin(X: np.ndarray, V: np.ndarray, E: np.ndarray, grad0_norm: float, length_scale: float) -> np.ndarray:
    """V_d > 0 off the goal, per row (J/J): for |x| >= 1e-3 length_scale strictly (V/E when
    V > 0, else min(V/E, 0) - tol), closer in (V + |grad V_d(0)| |x|)/E + tol (the goal's
    own rounding); E the energy-noise scale."""
    tol_p = TOLERANCES["positivity"]
    r = row_norms(X)
    loose = safe_ratio(V + grad0_norm * r, E) + tol_p
    strict = np.where(V > 0.0, safe_ratio(V, E), np.minimum(safe_ratio(V, E), 0.0) - tol_p)
    return np.where(r >= 1e-3 * length_scale, strict, loose)


def check_minimum_at_goal(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    length_scale: float = 1.0,
) -> CheckResult:
    """V_d(0) = 0, grad V_d(0) = 0 and V_d(x) > 0 for x != 0 (the goal is the strict
    global minimum), each to a relative tolerance."""
    tol_v, tol_x, tol_p = TOLERANCES["goal_value"], TOLERANCES["goal_offset"], TOLERANCES["positivity"]
    run = CheckRun(policy, "minimum_at_goal", _MINIMUM_MEANING, tol_v)
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim
    ell = float(length_scale)
    facts: dict[str, Any] = {}
    g0n = [0.0]
    V0 = [0.0]

    def goal():
        zero = np.zeros((1, dim))
        V0[0] = float(probe.V(zero)[0])
        g0 = probe.G(zero)[0]
        g0n[0] = float(np.linalg.norm(g0))
        rng = np.random.default_rng(check_seed(seed, "minimum_at_goal:ring"))
        ring = np.concatenate([np.eye(dim), -np.eye(dim), vst.unit_rows(rng, 8, dim, 0.0)]) * ell
        Vr, Gr = probe.V(ring), probe.G(ring)
        E_ref = float(np.max(probe.energy_scale(ring, Vr, Gr)))
        F_ref = float(np.max(row_norms(Gr)))
        facts.update({"V(0)": V0[0], "grad V(0)": g0.tolist(), "|grad V(0)|": g0n[0], "E_ref": E_ref})
        tr.offer("value_at_goal", np.array([tol_v - float(safe_ratio(abs(V0[0]), E_ref))]),
                 lambda i: {"x": [0.0] * dim, "V(0)": V0[0], "E_ref": E_ref})
        if g0n[0] == 0.0:
            delta = 0.0
        else:
            ghat = g0 / g0n[0]
            rho = tol_x * ell
            Gp = probe.G(np.stack([rho * ghat, -rho * ghat]))
            kappa = float(np.dot(ghat, Gp[0] - Gp[1]) / (2.0 * rho))
            delta = g0n[0] / kappa if kappa > 0 else math.inf
            facts["curvature_along_grad"] = kappa
            # descent probe along -grad V(0): a dip below V(0) is a minimum elsewhere
            ts = ell * 10.0 ** np.arange(-12.0, 1.0)
            Xd = -ts[:, None] * ghat[None]
            Vd, Gd = probe.V(Xd), probe.G(Xd)
            Ed = probe.energy_scale(Xd, Vd, Gd)
            pos = _positivity(Xd, Vd, Ed)
            tr.offer("positivity", pos, lambda i: {"x": row_list(Xd, i), "V(x)": float(Vd[i]), "probe": "descent along -grad V(0)"})
        facts["implied_minimiser_offset"] = delta
        facts["F_ref"] = F_ref
        by_offset = 1.0 - delta / (tol_x * ell)
        by_force = 1.0 - float(safe_ratio(g0n[0], TOLERANCES["goal_force"] * F_ref))
        tr.offer("gradient_at_goal", np.array([max(by_offset, by_force)]),
                 lambda i: {"x": [0.0] * dim, "grad V(0)": g0.tolist(), "implied_minimiser_offset": delta,
                            "force_ratio": float(safe_ratio(g0n[0], F_ref))})

    def _positivity(X, V, E):
        return positivity_margin(X, V, E, g0n[0], ell)

    def body(X) -> float:
        V, G = probe.V(X), probe.G(X)
        E = probe.energy_scale(X, V, G)
        return tr.offer("positivity", _positivity(X, V, E), lambda i: {"x": row_list(X, i), "V(x)": float(V[i]), "E(x)": float(E[i])})

    guarded(tr, goal)
    run_search(vst.states(dim, batch, 1e-9 * ell, 1e4 * ell), body, examples, check_seed(seed, "minimum_at_goal"), tr)
    return run.result({"goal": facts})


# ============================================================================ radial unboundedness
_RADIAL_MEANING = (
    "min over rays of: (V_d(r_{j+1} e) - V_d(r_j e))/(E_j + E_{j+1}) + tol (increasing); "
    "grad V_d.e/|grad V_d| - tol_slope at the three largest radii (positive slope); "
    "d log(V_d - V_d(0))/d log r - 0.5 at the largest radius (at least square-root growth; "
    "a convex V_d with its minimum at 0 has >= 1); dimensionless"
)


def check_radial_unboundedness(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 20,
    rays: int = 16,
    length_scale: float = 1.0,
    max_radius: float = 1e4,
) -> CheckResult:
    """V_d grows along rays: increasing on a log-spaced radius grid from 1e-3 to
    ``max_radius`` (x length_scale), with a positive radial slope and at least
    square-root growth at large radius."""
    tol, tol_s, rho_min = TOLERANCES["positivity"], TOLERANCES["radial_slope"], TOLERANCES["radial_growth"]
    run = CheckRun(policy, "radial_unboundedness", _RADIAL_MEANING, tol)
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim
    ell = float(length_scale)
    top = math.log10(max_radius)
    nr = int(round(2 * (top + 3))) + 1
    V0 = [None]

    def body(sample) -> float:
        dirs, shift = sample
        if V0[0] is None:
            V0[0] = float(probe.V(np.zeros((1, dim)))[0])
        expo = -3.0 + 0.5 * (np.arange(nr) - 1 + shift)
        expo = np.minimum(expo, top)
        radii = ell * 10.0**expo
        X = radii[None, :, None] * dirs[:, None, :]  # (R, J, dim)
        R, J = X.shape[:2]
        flat = X.reshape(-1, dim)
        V = probe.V(flat).reshape(R, J)
        G = probe.G(flat).reshape(R, J, dim)
        E = probe.energy_scale(flat, V.ravel(), G.reshape(-1, dim)).reshape(R, J)
        dV = V[:, 1:] - V[:, :-1]
        mono = safe_ratio(dV, E[:, 1:] + E[:, :-1]) + tol
        worst = tr.offer("increasing", mono, lambda i: {
            "direction": row_list(dirs, i // (J - 1)), "r_inner": float(radii[i % (J - 1)]),
            "r_outer": float(radii[i % (J - 1) + 1]), "V_inner": float(V.ravel()[i // (J - 1) * J + i % (J - 1)]),
            "V_outer": float(V.ravel()[i // (J - 1) * J + i % (J - 1) + 1])})
        slope = np.sum(G * dirs[:, None, :], axis=-1)
        cos = safe_ratio(slope, np.linalg.norm(G, axis=-1))[:, -3:]
        worst = min(worst, tr.offer("positive_slope", cos - tol_s, lambda i: {
            "direction": row_list(dirs, i // 3), "radius": float(radii[J - 3 + i % 3]),
            "radial_slope": float(slope[i // 3, J - 3 + i % 3])}))
        rise = V[:, -1] - V0[0]
        growth = np.where(rise > 0, safe_ratio(slope[:, -1] * radii[-1], rise), -np.inf)
        worst = min(worst, tr.offer("growth", np.minimum(growth - rho_min, 1.0), lambda i: {
            "direction": row_list(dirs, i), "radius": float(radii[-1]), "V": float(V[i, -1]),
            "log_slope": float(growth[i])}))
        return worst

    strat = st.tuples(vst.directions(dim, rays), st.floats(0.0, 1.0))
    run_search(strat, body, examples, check_seed(seed, "radial_unboundedness"), tr)
    return run.result({"max_radius": max_radius * ell})


