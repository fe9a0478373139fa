"""The built-in policy checks, registered with their budget field, tolerance and margin
meaning (verify.registry): the hypothesis checks of verify.properties, with the domain
falsifier (verify.falsifier) folded into convexity, and gradient_continuity (C^1)."""

from __future__ import annotations

import time

import numpy as np

from . import falsifier
from .properties import (
    TOLERANCES,
    CheckResult,
    PolicyEvaluationError,
    check_action_structure,
    check_convexity,
    check_damping_positive_definite,
    check_minimum_at_goal,
    check_passivity,
    check_radial_unboundedness,
)
from .registry import PolicyContext, register
from .search import _Probe
from .results import plain as _plain

# ============================================================================ checks
def _merge_falsifier(res: CheckResult, fz: dict, criterion: str, what: str) -> CheckResult:
    """Fold a falsifier run into a hypothesis check's result (worst margin wins)."""
    res.evaluations += int(fz["evaluations"])
    res.details.setdefault("sub_margins", {})[criterion] = fz["margin"]
    res.details["falsifier"] = _plain({k: v for k, v in fz.items() if k not in ("counterexample",)})
    if fz["margin"] < res.margin:
        res.margin = float(fz["margin"])
        ce = dict(fz["counterexample"] or {})
        ce["criterion"] = criterion
        res.counterexample = _plain(ce)
        res.details["worst_criterion"] = criterion
    if fz["margin"] < 0 and res.passed:
        res.passed = False
        res.message = f"FAILED: {criterion} violated, margin {fz['margin']:.3e} ({what})"
    return res


def _probe_or_none(policy):
    try:
        return _Probe(policy), None
    except PolicyEvaluationError as exc:
        return None, exc


def _falsifier_error(res: CheckResult, exc: PolicyEvaluationError) -> CheckResult:
    if res.passed:
        res.fail(f"the policy could not be evaluated by the domain search: {exc}")
        if exc.state is not None:
            res.counterexample = _plain(exc.state)
    return res


_CURVATURE_MEANING = (
    "; domain search: (kappa + rounding) / median |kappa| with kappa = (V(x+he) + V(x-he) - 2V(x)) / h^2 over a "
    "covering of |x| <= workspace refined by local search (curvature along e, N/m over N/m)"
)


@register("policy", "convexity", budget_key="convexity", tolerance=TOLERANCES["convexity"],
          margin_meaning="midpoint / first-order / Hessian slack over E + tol" + _CURVATURE_MEANING, order=10)
def _run_convexity(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    res = check_convexity(ctx.policy, seed=ctx.seed, examples=b.convexity, batch=b.batch,
                          length_scale=ctx.length_scale)
    if b.cover > 0:
        probe, _ = _probe_or_none(ctx.policy)
        if probe is None:
            return res
        try:
            fz = falsifier.falsify_curvature(probe.V, probe.dim, ctx.domain.workspace, b.cover, b.refine,
                                             b.refine_steps, ctx.rng("convexity:domain"), TOLERANCES["convexity"])
        except PolicyEvaluationError as exc:
            return _falsifier_error(res, exc)
        res.margin_meaning += _CURVATURE_MEANING
        _merge_falsifier(res, fz, "domain_curvature", "negative curvature of V_d found by the domain search")
    return res


@register("policy", "minimum_at_goal", budget_key="minimum_at_goal", tolerance=TOLERANCES["goal_value"],
          margin_meaning="value / gradient at the goal and positivity elsewhere", order=20)
def _run_minimum(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    return check_minimum_at_goal(ctx.policy, seed=ctx.seed, examples=b.minimum_at_goal, batch=b.batch,
                                 length_scale=ctx.length_scale)


@register("policy", "damping_positive_definite", budget_key="damping_positive_definite",
          tolerance=TOLERANCES["damping_ratio"], margin_meaning="lambda_min(D)/lambda_max(D) - tau; symmetry", order=30)
def _run_damping(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    return check_damping_positive_definite(ctx.policy, seed=ctx.seed, examples=b.damping_positive_definite,
                                           batch=b.batch, velocity_scale=ctx.velocity_scale,
                                           max_speed=max(1e5, ctx.domain.max_speed / ctx.velocity_scale))


@register("policy", "action_structure", budget_key="action_structure", tolerance=TOLERANCES["action"],
          margin_meaning="|u + grad V_d + D v| relative; gradient vs finite differences", order=40)
def _run_action(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    return check_action_structure(ctx.policy, seed=ctx.seed, examples=b.action_structure, batch=b.batch,
                                  length_scale=ctx.length_scale, velocity_scale=ctx.velocity_scale)


@register("policy", "radial_unboundedness", budget_key="radial_unboundedness", tolerance=TOLERANCES["positivity"],
          margin_meaning="V_d increasing along rays, positive slope, growth", order=50)
def _run_radial(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    return check_radial_unboundedness(ctx.policy, seed=ctx.seed, examples=b.radial_unboundedness,
                                      length_scale=ctx.length_scale)


@register("policy", "passivity", budget_key="passivity", tolerance=TOLERANCES["power_identity"],
          margin_meaning="pointwise power identity and RK4 energy ledger", order=60)
def _run_passivity(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    return check_passivity(ctx.policy, seed=ctx.seed, examples=b.passivity, batch=b.batch, ledger_examples=b.ledger,
                           trajectories=b.trajectories, steps=b.steps, length_scale=ctx.length_scale,
                           velocity_scale=ctx.velocity_scale)


_C1_MEANING = ("1 - rho / 0.1, rho = |grad V_d(hi) - grad V_d(lo)| (less rounding) on a segment bisected "
               "`bisections` times over the change on the original segment (the segments with the largest "
               "change per length against the median: the Lipschitz estimate); dimensionless")


@register("policy", "gradient_continuity", budget_key="continuity", tolerance=falsifier.RHO_MAX,
          margin_meaning=_C1_MEANING, order=70)
def _run_c1(ctx: PolicyContext) -> CheckResult:
    """C^1: grad V_d continuous (the proof needs a C^1 Lyapunov function)."""
    t0 = time.perf_counter()
    b = ctx.budget
    probe, exc = _probe_or_none(ctx.policy)
    if probe is None:
        return CheckResult("gradient_continuity", False, -np.finfo(np.float64).max, falsifier.RHO_MAX, _C1_MEANING,
                           exc.state, 0, time.perf_counter() - t0, f"FAILED: the policy could not be evaluated: {exc}",
                           {"error": str(exc)})
    try:
        fz = falsifier.falsify_gradient_continuity(probe.G, probe.dim, ctx.domain.workspace, b.continuity,
                                                   b.bisections, ctx.rng("gradient_continuity"))
    except PolicyEvaluationError as exc:
        return CheckResult("gradient_continuity", False, -np.finfo(np.float64).max, falsifier.RHO_MAX, _C1_MEANING,
                           exc.state, probe.evaluations, time.perf_counter() - t0,
                           f"FAILED: the policy could not be evaluated: {exc}", {"error": str(exc)})
    m = fz["margin"]
    ce = fz["counterexample"]
    if m >= 0:
        msg = "OK: no gradient jump in {} segments (bisected {} times)".format(fz["segments"], b.bisections)
    else:
        msg = ("FAILED: grad V_d jumps by {:.3g} N across a {:.2g} m segment at |x| = {:.3g} m (it changed by "
               "{:.3g} N over {:.2g} m): V_d is not C^1, the action is discontinuous".format(
                   ce["gradient_change_N"], ce["segment_m"], float(np.linalg.norm(ce["x"])),
                   ce["initial_gradient_change_N"], ce["initial_segment_m"]))
    details = {"sub_margins": {"gradient_jump": m}, "worst_criterion": "gradient_jump",
               "falsifier": {k: v for k, v in fz.items() if k != "counterexample"}}
    return CheckResult("gradient_continuity", m >= 0, m, falsifier.RHO_MAX, _C1_MEANING, ce, fz["evaluations"],
                       time.perf_counter() - t0, msg, details)


