"""Checks of the damping and of the action structure: D(v) symmetric positive definite,
action = -grad V_d - D(v) v with grad V_d consistent with V_d (see verify.search)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st

from . import strategies as vst
from .results import CheckResult
from .registry import check_seed
from .search import EPS, TOLERANCES, CheckRun, guarded, row_list, row_norms, run_search, safe_ratio

__all__ = ['check_damping_positive_definite', 'check_action_structure', 'damping_margins', 'action_margin']


# ============================================================================ damping
_DAMPING_MEANING = (
    "min over velocities of lambda_min(D(v))/lambda_max(D(v)) - tau dim (tau = "
    f"{TOLERANCES['damping_ratio']:.1e}: definite beyond the rounding of D's own scale) and of "
    "tol - ||D - D^T||_F/||D||_F (dimensionless)"
)


def damping_margins(D: np.ndarray) -> dict:
    """Margins of D(v) (batch (..., n, n)): "positive_definite" lambda_min / lambda_max -
    tau n (D = 0 gives -tau n: not definite) and "symmetric" tol - ||D - D^T||_F / ||D||_F,
    with the eigenvalues ("lambda") and the asymmetry."""
    tau, tol_s = TOLERANCES["damping_ratio"] * D.shape[-1], TOLERANCES["damping_symmetry"]
    Dt = np.swapaxes(D, -1, -2)
    asym = safe_ratio(np.linalg.norm(D - Dt, axis=(-2, -1)), np.linalg.norm(D, axis=(-2, -1)))
    lam = np.linalg.eigvalsh(0.5 * (D + Dt))
    ratio = safe_ratio(lam[..., 0], np.max(np.abs(lam), axis=-1))
    return {"positive_definite": ratio - tau, "symmetric": tol_s - asym, "lambda": lam, "asymmetry": asym}


def check_damping_positive_definite(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    velocity_scale: float = 1.0,
    max_speed: float = 1e5,
) -> CheckResult:
    """D(v) symmetric and positive definite at v = 0, at axis-aligned velocities of every
    decade from 1e-8 to ``max_speed`` (x velocity_scale) and at hypothesis-drawn velocities
    with log-uniform magnitudes over that range."""
    run = CheckRun(policy, "damping_positive_definite", _DAMPING_MEANING, TOLERANCES["damping_ratio"])
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim
    vs = float(velocity_scale)

    def evaluate(v) -> float:
        dm = damping_margins(probe.D(v))
        lam, asym = dm["lambda"], dm["asymmetry"]

        def describe(i):
            return {"v": row_list(v, i), "|v|": float(np.linalg.norm(v[i])), "lambda_min": float(lam[i, 0]),
                    "lambda_max": float(lam[i, -1]), "asymmetry": float(asym[i])}

        w = tr.offer("positive_definite", dm["positive_definite"], describe)
        return min(w, tr.offer("symmetric", dm["symmetric"], describe))

    def fixed():
        decades = 10.0 ** np.arange(-8.0, math.log10(max_speed) + 1e-9)
        eye = np.eye(dim)
        axis = (decades[:, None, None] * np.concatenate([eye, -eye])[None]).reshape(-1, dim)
        rng = np.random.default_rng(check_seed(seed, "damping_positive_definite:fixed"))
        rand = decades[:, None] * vst.unit_rows(rng, decades.size, dim, 0.0)
        evaluate(np.concatenate([np.zeros((1, dim)), axis, rand]) * vs)

    guarded(tr, fixed)
    run_search(vst.states(dim, batch, 1e-8 * vs, max_speed * vs, include_zero=True), evaluate, examples, check_seed(seed, "damping_positive_definite"), tr)
    return run.result({"max_speed": max_speed * vs})


# ============================================================================ action structure
_ACTION_MEANING = (
    "min of tol - |u + grad V_d + D(v) v| / (|u| + |grad V_d| + |D v| + F + 1e-3 F_ref) over (x, v) "
    "(batch and single-state calls), and of 1 - err/allowed for the directional "
    "derivative grad V_d.e against central differences of V_d (allowed: tol_fd |grad V_d| "
    "+ rounding at some step, or + twice the truncation bound (variation of grad V_d.e "
    "over the stencil) + rounding at the step where that is smallest); dimensionless"
)


def action_margin(u: np.ndarray, g: np.ndarray, Dv: np.ndarray, force_scale: np.ndarray, F_ref: float) -> np.ndarray:
    """tol - |u + grad V_d + D v| / (|u| + |grad V_d| + |D v| + F + 1e-3 F_ref) per row
    (N/N; >= 0: the action has the energy-shaping form to rounding)."""
    r = u + g + Dv
    scale = row_norms(u) + row_norms(g) + row_norms(Dv) + force_scale + 1e-3 * F_ref
    return TOLERANCES["action"] - safe_ratio(row_norms(r), scale)


def check_action_structure(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
    fd_points: int = 16,
) -> CheckResult:
    """action(x, v) = -grad V_d(x) - D(v) v (batched and single-state calls), and
    potential_grad consistent with central finite differences of potential."""
    tol, tol_fd = TOLERANCES["action"], TOLERANCES["finite_difference"]
    run = CheckRun(policy, "action_structure", _ACTION_MEANING, tol)
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim
    ell = float(length_scale)
    steps = 10.0 ** -np.arange(1.0, 7.01, 1.5)  # relative FD steps 1e-1 .. 1e-7

    F_ref = [None]

    def body(sample) -> float:
        x, v, fd_seed = sample
        if F_ref[0] is None:
            F_ref[0] = probe.reference_force(ell, velocity_scale, check_seed(seed, "action_structure:reference_force"))
        u = probe.U(x, v)
        g = probe.G(x)
        D = probe.D(v)
        Dv = np.einsum("bij,bj->bi", D, v)
        r = u + g + Dv
        scale = row_norms(u) + row_norms(g) + row_norms(Dv) + probe.force_scale(x) + 1e-3 * F_ref[0]

        def describe(i):
            return {"x": row_list(x, i), "v": row_list(v, i), "action": row_list(u, i),
                    "-grad V - D v": (-g[i] - Dv[i]).tolist(), "residual": float(np.linalg.norm(r[i]))}

        worst = tr.offer("action_equals_minus_grad_minus_Dv", action_margin(u, g, Dv, probe.force_scale(x), F_ref[0]),
                         describe)
        # single-state calls (a compiled fast path may serve them)
        k = min(2, x.shape[0])
        single = np.stack([probe.U(x[i], v[i]) for i in range(k)])
        rs = single + g[:k] + Dv[:k]
        worst = min(worst, tr.offer(
            "single_state_action", tol - safe_ratio(row_norms(rs), scale[:k]),
            lambda i: {"x": row_list(x, i), "v": row_list(v, i), "single_state_action": single[i].tolist(),
                       "batched_action": row_list(u, i)},
        ))
        # gradient vs central differences of the potential
        m = min(fd_points, x.shape[0])
        rng = np.random.default_rng(fd_seed)
        xf = x[:m]
        e = vst.unit_rows(rng, m, dim, 0.2)
        delta = (row_norms(xf) + 1e-3 * ell)[:, None] * steps[None]  # (m, S)
        Xp = xf[:, None, :] + delta[..., None] * e[:, None, :]
        Xm = xf[:, None, :] - delta[..., None] * e[:, None, :]
        Xpm = np.concatenate([Xp.reshape(-1, dim), Xm.reshape(-1, dim)])
        Vpm = probe.V(np.concatenate([Xpm, xf]))
        Gpm = probe.G(Xpm)
        ns = steps.size
        Vp = Vpm[: m * ns].reshape(m, ns)
        Vm = Vpm[m * ns : 2 * m * ns].reshape(m, ns)
        V0 = Vpm[2 * m * ns :]
        gf = g[:m]
        E = probe.energy_scale(xf, V0, gf)
        fd = (Vp - Vm) / (2.0 * delta)
        ge = np.sum(gf * e, axis=-1)
        gpe = np.sum(Gpm[: m * ns].reshape(m, ns, dim) * e[:, None], axis=-1)
        gme = np.sum(Gpm[m * ns :].reshape(m, ns, dim) * e[:, None], axis=-1)
        # truncation bound of a C^1 potential: the variation of grad V.e over the stencil
        trunc = np.maximum(np.abs(gpe - ge[:, None]), np.abs(gme - ge[:, None]))
        err = np.abs(fd - ge[:, None])
        rounding = 1e3 * EPS * (E[:, None] + np.abs(Vp) + np.abs(Vm)) / delta
        base = tol_fd * row_norms(gf)[:, None]
        # (a) at the step where truncation + rounding is smallest, the difference must be
        # within twice that (kinks of V_d's curvature are allowed); (b) or at some step
        # within rounding alone. A gradient off by a factor fails both.
        rows = np.arange(m)
        opt = np.argmin(trunc + rounding, axis=-1)
        score_opt = 1.0 - safe_ratio(err[rows, opt], base[:, 0] + 2.0 * (trunc + rounding)[rows, opt])
        per_step = 1.0 - safe_ratio(err, base + rounding)
        score = np.maximum(score_opt, np.max(per_step, axis=-1))
        best = np.where(score_opt >= np.max(per_step, axis=-1), opt, np.argmax(per_step, axis=-1))
        worst = min(worst, tr.offer(
            "gradient_matches_finite_differences", score,
            lambda i: {"x": row_list(xf, i), "direction": e[i].tolist(), "grad V.e": float(ge[i]),
                       "finite_difference": float(fd[i, best[i]]), "step": float(delta[i, best[i]])},
        ))
        return worst

    strat = st.tuples(
        vst.states(dim, batch, 1e-6 * ell, 1e4 * ell),
        vst.states(dim, batch, 1e-6 * velocity_scale, 1e4 * velocity_scale, include_zero=True),
        vst.seeds(),
    )
    run_search(strat, body, examples, check_seed(seed, "action_structure"), tr)
    return run.result()


