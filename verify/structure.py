"""Structural facts of an ESPolicy, read from its construction (not from behaviour): the
facts from which a certificate's conditions follow (evidence "proof"), see
verify.certificate for the table of facts and the checks they belong to."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import es_impedance as es

from .properties import check_activation
from .results import plain as _plain

# ============================================================================ structural
def _fact(name: str, check: str, ok: bool, detail: str, required: bool = True, **values: Any) -> dict:
    """A structural fact. ``required``: a failure fails ``check``; otherwise it only
    withholds the proof (the check keeps its search evidence)."""
    return _plain({"name": name, "check": check, "ok": bool(ok), "detail": detail, "required": bool(required),
                   "values": values})


def is_stock_policy(policy: Any) -> bool:
    """True when ``policy`` is exactly the library's ESPolicy with its own ICNN and
    damping networks (no subclass overrides the documented construction)."""
    return (type(policy) is es.ESPolicy and type(policy.potential_net) is es.ICNNPotential
            and type(policy.damping_net) is es.DampingNetwork)


def structural_facts(policy: Any, seed: int = 0, activation_examples: int = 20) -> dict | None:
    """Structural facts of an :class:`es_impedance.ESPolicy` (None for other objects):
    {"ok": bool, "facts": [{"name", "check", "ok", "detail", "values"}], "activation_check":
    CheckResult dict}."""
    if not isinstance(policy, es.ESPolicy):
        return None
    facts: list[dict] = []
    net = policy.potential_net
    # --- convexity: z-weights and activation
    try:
        zs = [np.asarray(w, dtype=np.float64) for w in net.effective_z_weights()]
        zmin = min(float(w.min()) for w in zs) if zs else 0.0
        nneg = sum(int((w < 0).sum()) for w in zs)
        facts.append(_fact(
            "z_weights_nonnegative", "convexity", zmin >= 0.0,
            f"min effective z-weight {zmin:.3e} ({nneg} negative of {sum(w.size for w in zs)})",
            min_effective_z_weight=zmin, negative_count=nneg,
        ))
    except Exception as exc:  # noqa: BLE001
        facts.append(_fact("z_weights_nonnegative", "convexity", False, f"could not read the z-weights: {exc}"))
    stock = is_stock_policy(policy)
    facts.append(_fact(
        "stock_structure", "action_structure", stock,
        "ESPolicy, ICNNPotential and DampingNetwork are the library's own classes (u = -S x - grad Psi - D(v) v "
        "by construction)" if stock else
        f"{type(policy).__name__} / {type(net).__name__} / {type(policy.damping_net).__name__}: a subclass may "
        "change the construction, so no condition is proved from structure", required=False,
        policy_type=type(policy).__name__, potential_type=type(net).__name__,
        damping_type=type(policy.damping_net).__name__,
    ))
    act = net.activation
    builtin = bool(getattr(act, "builtin", False))
    facts.append(_fact(
        "activation_builtin", "convexity", builtin,
        f"{act.name!r} is a built-in activation (its declared facts are the stated mathematics)" if builtin else
        f"{act.name!r} is not a built-in activation: its declarations are only checked behaviourally",
        required=False, activation=act.name,
    ))
    c1 = getattr(act, "c1", None)
    facts.append(_fact(
        "activation_c1", "gradient_continuity", c1 is True,
        {True: f"{act.name!r} declares C^1 (grad V_d continuous: the proof needs a C^1 V_d)",
         False: f"{act.name!r} declares it is NOT C^1: grad V_d (and the action) jump across its kinks",
         None: f"{act.name!r} does not declare C^1"}[c1],
        required=c1 is False, c1=c1,
    ))
    facts.append(_fact(
        "activation_declared_icnn", "convexity", bool(act.convex and act.nondecreasing),
        f"{act.name!r} declares convex={act.convex}, nondecreasing={act.nondecreasing}",
        activation=act.name, convex=act.convex, nondecreasing=act.nondecreasing,
    ))
    act_check = check_activation(act, seed=seed, examples=activation_examples)
    facts.append(_fact(
        "activation_behaviour", "convexity", act_check.passed,
        f"declared facts of {act.name!r} vs behaviour: {act_check.message}", margin=act_check.margin,
    ))
    # --- stiffness clamp
    lo, hi = policy.eta_bounds
    S = np.asarray(policy.stiffness, dtype=np.float64)
    eta = np.asarray(policy.eta, dtype=np.float64)
    ok_s = bool(lo > 0 and np.all(S >= lo) and np.all(S <= hi))
    facts.append(_fact(
        "stiffness_within_clamps", "radial_unboundedness", ok_s,
        f"S in [{S.min():.3e}, {S.max():.3e}], clamps [{lo:.3e}, {hi:.3e}], raw eta in [{eta.min():.3e}, {eta.max():.3e}]",
        stiffness=S, eta=eta, eta_bounds=[lo, hi],
    ))
    # --- centring
    try:
        c = policy.centering
        status = c.status
    except Exception as exc:  # noqa: BLE001
        c, status = None, f"unavailable ({exc})"
    bias_max = 0.0
    if net.bias:
        bs = [np.asarray(w["b"], dtype=np.float64) for w in net.weights()]
        bias_max = max(float(np.abs(b).max()) for b in bs) if bs else 0.0
    needs = bool(net.needs_centering)
    ok_c = (not needs and status == "not_needed") or (needs and status == "centred")
    why = "no biases and g(0) = g'(0) = 0" if not needs else f"biases={net.bias} (max |b| {bias_max:.3e}), activation g(0)={act.value_at_zero}, g'(0)={act.slope_at_zero}"
    facts.append(_fact(
        "potential_centred", "minimum_at_goal", ok_c,
        f"centring status {status!r}; {why}",
        status=status, needs_centering=needs, max_abs_bias=bias_max,
        solver=getattr(c, "solver", None), solver_status=getattr(c, "solver_status", None),
        offset=np.asarray(getattr(c, "offset", np.zeros(policy.dim))).tolist(),
    ))
    if c is not None and status == "centred":
        x_star = np.asarray(c.offset, dtype=np.float64)
        psi_star, g_star, _ = net.evaluate(net.params, x_star, order=1)
        psi_star = float(psi_star)
        mismatch = abs(psi_star - float(c.value))
        scale = abs(psi_star) + abs(float(c.value)) + float(np.linalg.norm(g_star)) * float(np.linalg.norm(x_star))
        ok_v = mismatch <= 1e-8 * scale or mismatch == 0.0
        facts.append(_fact(
            "centring_consistent", "minimum_at_goal", ok_v,
            f"Psi(x*) = {psi_star:.6e} vs recorded {float(c.value):.6e}; |grad Psi(x*)| = {float(np.linalg.norm(g_star)):.3e}",
            psi_at_offset=psi_star, recorded_value=float(c.value), grad_norm_at_offset=float(np.linalg.norm(g_star)),
        ))
    # --- damping floor
    dn = policy.damping_net
    eps, d_min = float(dn.eps), float(dn.d_min)
    facts.append(_fact("damping_eps_positive", "damping_positive_definite", eps > 0 and math.isfinite(eps),
                       f"eps = {eps:.3e}", eps=eps))
    facts.append(_fact("damping_d_min_positive", "damping_positive_definite", d_min > 0 and math.isfinite(d_min),
                       f"d_min = {d_min:.3e} (lambda_min(D) >= d_min by construction)", d_min=d_min))
    info = {
        "uses_kernel": bool(policy.uses_kernel),
        "potential_type": type(net).__name__,
        "damping_type": type(dn).__name__,
        "num_params": int(policy.num_params),
    }
    return _plain({"ok": all(f["ok"] for f in facts if f["required"]), "facts": facts, "info": info,
                   "activation_check": act_check.to_dict()})


