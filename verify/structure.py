"""Structural facts of an ESPolicy, read from its construction (not from its behaviour):
the facts from which a certificate's conditions follow (evidence "proof"); see
verify.certificate for the table of facts and the checks they belong to.

A required fact that fails is a finding about the object (it fails its check). A fact can
prove a condition only for the canonical artefact: ``stock_structure`` holds only when the
object is exactly the canonical ESPolicy rebuilt from its own architecture and parameters
(verify.artefact.compare_to_canonical: classes, no instance or class patches, a genuine
built-in activation, the kernel tables, identical behaviour at sampled states), and every
proof needs it. Otherwise the certificate is about the object, with search evidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

import es_impedance as es

from .artefact import Comparison, PolicyArtefact, artefact_of, compare_to_canonical, rebuild
from .properties import check_activation
from .results import plain as _plain

__all__ = ["structural_facts", "derive_structure", "DerivedStructure", "is_stock_policy"]


# ============================================================================ structural
def _fact(name: str, check: str, ok: bool, detail: str, required: bool = True, **values: Any) -> dict:
    """A structural fact. ``required``: a failure fails ``check``; otherwise it only
    withholds the proof (the check keeps its search evidence)."""
    return _plain({"name": name, "check": check, "ok": bool(ok), "detail": detail, "required": bool(required),
                   "values": values})


@dataclass
class DerivedStructure:
    """The artefact of a policy object, its canonical rebuild (None when it cannot be
    built), the object-vs-canonical comparison and the structural facts dict."""

    artefact: PolicyArtefact
    canonical: Any
    comparison: Comparison
    facts: dict


def is_stock_policy(policy: Any) -> bool:
    """True when ``policy`` is exactly the canonical ESPolicy of its own artefact: the
    library's classes with no override, a genuine built-in activation, the canonical
    kernel tables and identical behaviour at sampled states (verify.artefact)."""
    art = artefact_of(policy)
    if art is None or not art.activation_builtin:
        return False
    try:
        can = rebuild(art)
    except Exception:  # noqa: BLE001
        return False
    return compare_to_canonical(policy, can).canonical


def structural_facts(policy: Any, seed: int = 0, activation_examples: int = 20) -> dict | None:
    """Structural facts of an :class:`es_impedance.ESPolicy`'s canonical rebuild (None for
    other objects): {"ok": bool, "facts": [{"name", "check", "ok", "detail", "required",
    "values"}], "info", "activation_check": CheckResult dict, "comparison"}."""
    derived = derive_structure(policy, seed=seed, activation_examples=activation_examples)
    return None if derived is None else derived.facts


def derive_structure(policy: Any, seed: int = 0, activation_examples: int = 20, *, workspace: float = 1.5,
                     max_speed: float = 1e4, agreement_states: int | None = None) -> DerivedStructure | None:
    """Artefact, canonical rebuild, comparison and structural facts of ``policy`` (None
    when it is not an ESPolicy: a black box has no structure to prove from).
    ``agreement_states``: states of the behavioural comparison (default
    verify.artefact.AGREEMENT_STATES; 0 for an object that ``load_policy`` just built, which
    is its canonical rebuild by construction, so only the structure is compared)."""
    art = artefact_of(policy)
    if art is None:
        return None
    facts: list[dict] = []
    canonical, why = None, ""
    try:
        canonical = rebuild(art, activation=policy.potential_net.activation)
    except Exception as exc:  # noqa: BLE001 - a parameter vector the library refuses
        why = f"{type(exc).__name__}: {exc}"
    finite = bool(np.isfinite(art.params).all())
    facts.append(_fact(
        "artefact_rebuilds", "action_structure", canonical is not None,
        "the canonical ESPolicy rebuilds from the architecture and the parameter vector" if canonical is not None
        else f"the canonical ESPolicy cannot be rebuilt from the artefact ({why})",
        parameters_finite=finite,
    ))
    if canonical is None:
        comparison = Comparison(False, [f"no canonical rebuild ({why})"], 0, float("inf"))
    else:
        kw = {} if agreement_states is None else {"states": agreement_states}
        comparison = compare_to_canonical(policy, canonical, workspace=workspace, max_speed=max_speed, seed=seed, **kw)
    # The facts describe the object's own construction: a required fact that fails is a real
    # finding about what runs. They prove a condition only when the object IS its canonical
    # rebuild (stock_structure), i.e. when they are facts of the canonical artefact too.
    src = policy
    net = src.potential_net
    # --- convexity: z-weights (NaN-aware: a NaN is neither >= 0 nor counted as "not negative")
    try:
        zs = [np.asarray(w, dtype=np.float64) for w in net.effective_z_weights()]
        total = sum(w.size for w in zs)
        nonfinite = sum(int((~np.isfinite(w)).sum()) for w in zs)
        nneg = sum(int((w < 0).sum()) for w in zs)
        zmin = min((float(np.min(w)) for w in zs if w.size), default=0.0)
        ok_z = nonfinite == 0 and nneg == 0
        facts.append(_fact(
            "z_weights_nonnegative", "convexity", ok_z,
            f"min effective z-weight {zmin:.3e} ({nneg} negative, {nonfinite} not finite, of {total})",
            min_effective_z_weight=zmin, negative_count=nneg, nonfinite_count=nonfinite,
        ))
    except Exception as exc:  # noqa: BLE001
        facts.append(_fact("z_weights_nonnegative", "convexity", False, f"could not read the z-weights: {exc}"))
    stock = comparison.canonical
    kind = ("genuine built-in" if art.activation_builtin else "genuine registered" if art.activation_registered
            else "its own")
    facts.append(_fact(
        "stock_structure", "action_structure", stock,
        "the object is exactly the canonical ESPolicy of its artefact (library classes, no override, "
        f"{kind} activation, canonical kernel tables, identical at {comparison.states} sampled states): "
        "u = -S x - grad Psi - D(v) v by construction" if stock else
        "the object differs from the canonical ESPolicy of its artefact, so the certificate is about the object "
        "and no condition is proved from structure: " + "; ".join(comparison.differences[:6]),
        required=False, policy_type=type(policy).__name__, differences=comparison.differences,
    ))
    act = net.activation
    builtin = art.activation_builtin
    facts.append(_fact(
        "activation_builtin", "convexity", builtin,
        f"{act.name!r} is a genuine built-in activation (registered factory, same code and parameters: its "
        "declared facts are the stated mathematics)" if builtin else
        f"{getattr(act, 'name', act)!r} is not a genuine built-in activation: its declarations are only checked "
        "behaviourally", required=False, activation=getattr(act, "name", None),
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
        f"declared facts of {act.name!r} vs behaviour: {act_check.report_message()}", margin=act_check.margin,
    ))
    # --- stiffness clamp
    lo, hi = src.eta_bounds
    S = np.asarray(src.stiffness, dtype=np.float64)
    eta = np.asarray(src.eta, dtype=np.float64)
    ok_s = bool(lo > 0 and np.all(S >= lo) and np.all(S <= hi))
    facts.append(_fact(
        "stiffness_within_clamps", "radial_unboundedness", ok_s,
        f"S in [{S.min():.3e}, {S.max():.3e}], clamps [{lo:.3e}, {hi:.3e}], raw eta in [{eta.min():.3e}, {eta.max():.3e}]",
        stiffness=S, eta=eta, eta_bounds=[lo, hi],
    ))
    # --- centring
    try:
        c = src.centering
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
        offset=np.asarray(getattr(c, "offset", np.zeros(src.dim))).tolist(),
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
    dn = src.damping_net
    eps, d_min = float(dn.eps), float(dn.d_min)
    facts.append(_fact("damping_eps_positive", "damping_positive_definite", eps > 0 and math.isfinite(eps),
                       f"eps = {eps:.3e}", eps=eps))
    facts.append(_fact("damping_d_min_positive", "damping_positive_definite", d_min > 0 and math.isfinite(d_min),
                       f"d_min = {d_min:.3e} (lambda_min(D) >= d_min by construction)", d_min=d_min))
    info = {
        "uses_kernel": bool(src.uses_kernel),
        "policy_type": type(policy).__name__,
        "potential_type": type(policy.potential_net).__name__,
        "damping_type": type(policy.damping_net).__name__,
        "num_params": int(src.num_params),
    }
    out = _plain({"ok": all(f["ok"] for f in facts if f["required"]), "facts": facts, "info": info,
                  "activation_check": act_check.to_dict(), "comparison": comparison.to_dict()})
    return DerivedStructure(art, canonical, comparison, out)


