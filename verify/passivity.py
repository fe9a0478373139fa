"""Passivity of the policy on random Lagrangian systems: pointwise power identity and RK4
energy ledgers (see verify.search and verify.systems)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st

from . import strategies as vst
from .results import CheckResult
from .registry import check_seed
from .search import TOLERANCES, CheckRun, Probe, row_list, row_norms, run_search, safe_ratio

__all__ = ['check_passivity', 'power_margins']


# ============================================================================ passivity
_PASSIVITY_MEANING = (
    "min of: tol - |dV/dt - (v.f - v.D v)| / (sum of |terms|) at sampled states of random "
    "Lagrangian systems (pointwise power identity, dV/dt = grad V_d.v + v.M a + v.Mdot v/2 "
    "with M a = u + f - C v); tol - (dV/dt - v.f) / (sum of |terms|) (power inequality: "
    "passivity itself) and v.D(v).v / (|v| |D(v) v|) + tol (the damping dissipates); "
    "(bound - R)/scale along RK4 trajectories (energy ledger R = H(t) - H(0) + dissipated, "
    "bound = safety * accumulated step-doubling error + tol scale) and the same with R - W_D "
    "(ledger inequality: stored energy plus the environment's dissipation never above H(0), "
    "W_D the policy's dissipation); dimensionless"
)


def power_margins(v: np.ndarray, power_excess: np.ndarray, scale: np.ndarray, vDv: np.ndarray,
                  Dv: np.ndarray) -> dict:
    """The pointwise passivity inequalities per row (dimensionless, >= 0 holds):

    * "power_inequality": tol - (dV/dt - v.f) / scale with ``power_excess`` = dV/dt - v.f
      (W; for any gravity-compensated Lagrangian system it equals v.(grad V_d + u), so a
      negative damping direction or a non-passive action term makes it positive) and
      ``scale`` the sum of the magnitudes of the power terms (W);
    * "dissipation_nonnegative": v.D(v).v / (|v| |D(v) v|) + tol (v = 0: tol).
    """
    tol = TOLERANCES["power_inequality"]
    return {"power_inequality": tol - safe_ratio(power_excess, scale),
            "dissipation_nonnegative": safe_ratio(vDv, row_norms(v) * row_norms(Dv)) + tol}


def check_passivity(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    ledger_examples: int = 4,
    trajectories: int = 6,
    steps: int = 100,
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
) -> CheckResult:
    """Passivity dV/dt <= v^T f_ext for random fully actuated Lagrangian systems with
    random SPD configuration-dependent inertia (exact Christoffel Coriolis terms) and
    random passive contacts (springs, dampers, one-sided walls).

    (1) pointwise, at sampled states: the identity dV/dt = v^T f - v^T D(v) v
    ("power_identity") and, separately, the inequality itself: dV/dt - v^T f <= tol scale
    ("power_inequality") and v^T D(v) v >= -tol |v| |D(v) v| ("dissipation_nonnegative") --
    a policy whose damping is negative somewhere keeps the identity but fails these;
    (2) ledger: along RK4 trajectories with step doubling (h from the local stiffness,
    damping and Coriolis rates, refined when the visited states need it), R(t) = H(t) -
    H(0) + W(t) <= safety * (accumulated per-step error bound) + tol scale ("ledger"), with
    H = V_d + KE + E_env and W the energy dissipated by D and the contacts' dampers, and
    R(t) - W_D(t) <= the same bound ("ledger_inequality", W_D the policy's own
    dissipation: the stored energy plus what the environment dissipated never rises; see
    :class:`verify.systems.LedgerRun`). The domain search of the pointwise inequality is
    added by the registered check (verify.checks_policy).
    """
    tol, tol_l, safety = TOLERANCES["power_identity"], TOLERANCES["ledger"], TOLERANCES["ledger_safety"]
    run = CheckRun(policy, "passivity", _PASSIVITY_MEANING, tol)
    if run.probe is None:
        return run.result()
    probe, tr, dim = run.probe, run.tracker, run.probe.dim
    ell, vs = float(length_scale), float(velocity_scale)
    ledger_info: dict[str, Any] = {"runs": 0, "worst_residual": -math.inf, "worst_error_bound": 0.0,
                                   "initial_steps": [], "accepted_steps": 0, "rejected_steps": 0}
    local_tol = TOLERANCES["ledger_local"]
    skew = [0.0]

    def pointwise(sample) -> float:
        system, x, v = sample
        u = probe.U(x, v)
        g = probe.G(x)
        D = probe.D(v)
        t = system.dynamics_terms(x, v, u)
        skew[0] = max(skew[0], system.inertia.skew_defect(x[:4], v[:4]))
        if skew[0] > 1e-9:
            raise RuntimeError(f"verify.systems: dM/dt - 2C is not skew-symmetric (defect {skew[0]:.2e})")
        gv = np.sum(g * v, axis=-1)
        Ma = np.einsum("bij,bj->bi", t["M"], t["a"])
        vMa = np.sum(v * Ma, axis=-1)
        vMdv = 0.5 * np.einsum("bi,bij,bj->b", v, t["Mdot"], v)
        dVdt = gv + vMa + vMdv
        vf = np.sum(v * t["f"], axis=-1)
        vDv = np.einsum("bi,bij,bj->b", v, D, v)
        vu = np.sum(v * u, axis=-1)
        vCv = np.einsum("bi,bij,bj->b", v, t["C"], v)
        res = dVdt - (vf - vDv)
        scale = np.abs(gv) + np.abs(vMa) + np.abs(vMdv) + np.abs(vf) + np.abs(vDv) + np.abs(vu) + np.abs(vCv)

        def describe(i):
            return {"x": row_list(x, i), "v": row_list(v, i), "dV/dt": float(dVdt[i]), "v.f": float(vf[i]),
                    "v.D.v": float(vDv[i]), "residual": float(res[i]), "system": system.description}

        worst = tr.offer("power_identity", tol - safe_ratio(np.abs(res), scale), describe)
        Dv = np.einsum("bij,bj->bi", D, v)
        pm = power_margins(v, dVdt - vf, scale, vDv, Dv)
        worst = min(worst, tr.offer("power_inequality", pm["power_inequality"], describe))
        return min(worst, tr.offer("dissipation_nonnegative", pm["dissipation_nonnegative"], describe))

    def ledger(sample) -> float:
        system, x0, v0 = sample
        h = _time_step(probe, system, x0, v0, ell)
        run = system.simulate_ledger(_Counted(probe), x0, v0, h, steps * h, local_tol=local_tol,
                                     max_iterations=8 * steps)
        ledger_info["runs"] += 1
        ledger_info["initial_steps"].append(h)
        ledger_info["accepted_steps"] += int(run.accepted.sum())
        ledger_info["rejected_steps"] += run.rejected
        if not run.finite:
            return tr.offer("ledger", np.array([-1.0]), lambda i: {
                "x0": x0.tolist(), "v0": v0.tolist(), "h0": h,
                "reason": f"simulation diverged: {run.error}", "system": system.description})
        R, Eb, S = run.residual, run.error_bound, run.scale
        WD, EbD = run.policy_dissipation, run.policy_dissipation_error
        marg = safe_ratio(safety * Eb + tol_l * S - R, S)
        ledger_info["worst_residual"] = max(ledger_info["worst_residual"], float(np.max(safe_ratio(R, S))))
        ledger_info["worst_error_bound"] = max(ledger_info["worst_error_bound"], float(np.max(safe_ratio(Eb, S))))
        Ri = R - WD  # H(t) - H(0) + W_env(t): <= 0 for a passive policy
        marg_i = safe_ratio(safety * (Eb + EbD) + tol_l * (S + np.abs(WD)) - Ri, S + np.abs(WD))
        ledger_info["worst_inequality_residual"] = max(ledger_info.get("worst_inequality_residual", -math.inf),
                                                       float(np.max(safe_ratio(Ri, S + np.abs(WD)))))

        def describe(i):
            return {"x0": row_list(x0, int(run.traj[i])), "v0": row_list(v0, int(run.traj[i])), "t": float(run.times[i]),
                    "h0": h, "ledger_residual": float(R[i]), "policy_dissipation": float(WD[i]),
                    "stored_plus_environment_dissipation_gain": float(Ri[i]),
                    "integration_error_bound": float(Eb[i]), "energy_scale": float(S[i]),
                    "system": system.description}

        worst = tr.offer("ledger", marg, describe)
        return min(worst, tr.offer("ledger_inequality", marg_i, describe))

    sys_strat = vst.systems(dim, length_scale=ell)
    pw = st.tuples(sys_strat, vst.states(dim, batch, 1e-4 * ell, 1e3 * ell), vst.states(dim, batch, 1e-4 * vs, 1e3 * vs))
    run_search(pw, pointwise, examples, check_seed(seed, "passivity:pointwise"), tr)
    lg = st.tuples(sys_strat, vst.states(dim, trajectories, 1e-2 * ell, 3.0 * ell, explicit=1),
                   vst.states(dim, trajectories, 1e-2 * vs, 3.0 * vs, explicit=1))
    run_search(lg, ledger, ledger_examples, check_seed(seed, "passivity:ledger"), tr)
    details = {"ledger": ledger_info, "coriolis_skew_defect": skew[0]}
    return run.result(details)


class _Counted:
    """Adapter that routes the simulator's policy calls through a probe (validation and
    evaluation counts)."""

    def __init__(self, probe: Probe):
        self.p = probe

    def action(self, x, v):
        return self.p.U(x, v)

    def damping(self, v):
        return self.p.D(v)

    def potential(self, x):
        return self.p.V(x)


def _curvature(probe: Probe, X: np.ndarray, ell: float) -> float:
    """Largest curvature of V_d at states X (N/m): the Hessian's top eigenvalue where a
    Hessian exists, else central differences of the gradient along random directions."""
    if probe.has_hessian:
        H = probe.H(X)
        return float(np.max(np.abs(np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, -1, -2))))))
    rng = np.random.default_rng(0)
    e = vst.unit_rows(rng, X.shape[0], X.shape[1], 0.0)
    d = (1e-4 * (row_norms(X) + 1e-2 * ell))[:, None]
    G = probe.G(np.concatenate([X + d * e, X - d * e]))
    n = X.shape[0]
    return float(np.max(row_norms(G[:n] - G[n:]) / (2.0 * d[:, 0])))


def _time_step(probe: Probe, system, x0: np.ndarray, v0: np.ndarray, ell: float) -> float:
    """RK4 step (s) from the fastest rate at the initial states: sqrt(stiffness / mass),
    damping / mass and the Coriolis rate |v| |dM/dx| / mass."""
    M, dM = system.inertia.mass_and_derivative(x0)
    m_min = float(np.min(np.linalg.eigvalsh(M)[:, 0]))
    V = probe.V(x0)
    ke = 0.5 * np.einsum("bi,bij,bj->b", v0, M, v0)
    H0 = float(np.max(np.abs(V) + ke + system.environment.energy(x0)))
    kappa = _curvature(probe, x0, ell) + system.environment.stiffness_bound(2.0 * H0)
    D = probe.D(v0)
    lam_d = float(np.max(np.linalg.eigvalsh(0.5 * (D + np.swapaxes(D, -1, -2)))))
    env = system.environment
    lam_env = float(np.max(np.linalg.eigvalsh(env.damper))) if env.damper.size else 0.0
    if env.wall_damping.size:
        s = np.cbrt(3.0 * 2.0 * H0 / env.wall_stiffness)
        lam_env += float(np.sum(env.wall_damping * s))
    v_max = math.sqrt(2.0 * 2.0 * H0 / m_min)
    rate = max(
        math.sqrt(max(kappa, 0.0) / m_min),
        (lam_d + lam_env) / m_min,
        v_max * float(np.max(np.abs(dM))) * M.shape[-1] / m_min,
        1e-12,
    )
    return 0.05 / rate


