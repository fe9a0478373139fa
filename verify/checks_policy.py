"""The built-in policy checks, registered (verify.registry) with what each is proved from,
its budget fields, tolerance and margin meaning: the hypothesis checks of verify.properties, each searched
condition followed by the domain falsifier (verify.falsifier: a covering of the stated
domain and a local search climbing the condition's residual), and gradient_continuity (C^1).

Every searched check states its coverage in ``details["coverage"]`` (plain JSON: the
samples, their distribution over the domain |x| <= workspace, |v| <= max_speed, and under
"statement" the sentence of verify.search_coverage: which violation regions would have
been hit with probability >= 95 %).

Why one module of this length: the seven built-in policy checks and the domain-search
helpers they share; they register together (their order fields, budget fields and proofs
are read as one set).
"""

from __future__ import annotations

import math
import time

import numpy as np

import es_impedance as es
from es_impedance.policy.activations import activation_from_config
from es_impedance.policy.potential import ICNNPotential

from . import falsifier
from . import search_coverage as cov
from .bounds import potential_bounds
from .damping_checks import action_margin, damping_margins
from .passivity import power_margins
from .potential_checks import positivity_margin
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
from .registry import PolicyContext, budget_field, register
from .search import Probe
from .results import plain as _plain

__all__ = ["certified_gradient_lipschitz"]

#: decades of the log-radial half of the velocity covering (|v| from max_speed 1e-6 up)
_VELOCITY_DECADES = 6.0


# ============================================================================ helpers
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
        return Probe(policy), None
    except PolicyEvaluationError as exc:
        return None, exc


def _falsifier_error(res: CheckResult, exc: PolicyEvaluationError) -> CheckResult:
    if res.passed:
        res.fail(f"the policy could not be evaluated by the domain search: {exc}")
        if exc.state is not None:
            res.counterexample = _plain(exc.state)
    return res


def _dim(ctx: PolicyContext) -> int | None:
    """The policy's dimension, None when it has none (its checks already failed)."""
    try:
        d = int(ctx.policy.dim)
    except Exception:  # noqa: BLE001 - no protocol: the hypothesis check reported it
        return None
    return d if d >= 1 else None


def _positions(ctx: PolicyContext) -> cov.BallMixture:
    return cov.BallMixture(_dim(ctx), ctx.domain.workspace)


def _velocities(ctx: PolicyContext) -> cov.BallMixture:
    return cov.BallMixture(_dim(ctx), ctx.domain.max_speed, _VELOCITY_DECADES)


def _hypothesis_note(res: CheckResult, batch: int | None) -> str:
    if res.examples <= 0:
        return ""
    size = f" of {batch} states" if batch else ""
    return (f"plus {res.examples} hypothesis examples{size} with log-uniform magnitudes (concentrated near 0 and "
            f"along the axes: no volume statement)")


def _coverage(res: CheckResult, parts: list[dict], batch: int | None, extra: str = "") -> None:
    """Store the coverage dict (plain JSON) with its one-sentence statement."""
    statement = cov.join_statements(*(p["statement"] for p in parts), extra, _hypothesis_note(res, batch))
    res.details["coverage"] = _plain({"confidence": cov.CONFIDENCE, "parts": parts, "statement": statement})


def _state_pairs(pos: cov.BallMixture, vel: cov.BallMixture):
    """sample / project / step of the (x, v) searches (rows [x, v])."""
    dim = pos.dim

    def sample(g, n):
        return np.concatenate([pos.sample(g, n), vel.sample(g, n)], axis=1)

    def project(P):
        return np.concatenate([falsifier.clip_ball(P[:, :dim], pos.radius), falsifier.clip_ball(P[:, dim:], vel.radius)],
                              axis=1)

    def step(P):
        sx = 0.1 * np.linalg.norm(P[:, :dim], axis=-1, keepdims=True) + 1e-3 * pos.radius
        sv = 0.1 * np.linalg.norm(P[:, dim:], axis=-1, keepdims=True) + 1e-6 * vel.radius
        return np.concatenate([np.repeat(sx, dim, 1), np.repeat(sv, dim, 1)], axis=1)

    return sample, project, step


def _ball_search(mix: cov.BallMixture):
    """sample / project / step of a search over one ball (positions or velocities)."""

    def project(P):
        return falsifier.clip_ball(P, mix.radius)

    def step(P):
        s = 0.1 * np.linalg.norm(P, axis=-1, keepdims=True) + 1e-3 * mix.radius * 10.0 ** -(mix.decades - 3.0)
        return np.repeat(s, mix.dim, 1)

    return mix.sample, project, step


def _domain_search(res: CheckResult, ctx: PolicyContext, name: str, build, cover: int, criterion: str,
                   what: str, meaning: str) -> CheckResult:
    """Run the falsifier of one condition and fold it into ``res``.

    ``build(probe)`` returns (objective, sample, project, step, describe): the margin per
    parameter row, the covering distribution, the projection into the domain, the step
    scales and the counterexample of a row (a dict)."""
    b = ctx.budget
    probe, exc = _probe_or_none(ctx.policy)
    if probe is None:
        return _falsifier_error(res, exc)
    try:
        objective, sample, project, step, describe = build(probe)
        fz = falsifier.falsify(objective, sample, project, step, ctx.rng(f"{name}:domain"), cover=cover,
                               refine=b.refine, restarts=b.restarts, iterations=b.refine_steps)
        ce = describe(fz["params"][None])
    except PolicyEvaluationError as exc:
        return _falsifier_error(res, exc)
    ce["phase"] = fz["phase"]
    res.margin_meaning += meaning
    return _merge_falsifier(res, {"margin": fz["margin"], "counterexample": ce, "evaluations": probe.evaluations,
                                  "covered": fz["covered"], "refined": fz["refined"], "restarts": fz["restarts"]},
                            criterion, what)


def certified_gradient_lipschitz(policy) -> float | None:
    """A certified Lipschitz constant of grad V_d (N/m, the stiffness bound of
    verify.bounds) for a library ESPolicy whose classes are the library's own, with the
    activation's slope and curvature bounds taken from its registered factory (rebuilt
    from its name and parameters, never from the object's declarations); None otherwise.
    A :class:`verify.artefact.TrustedView` stands for its canonical policy only when the
    object was found identical to it."""
    from .artefact import TrustedView

    if isinstance(policy, TrustedView):
        policy = policy.identical_canonical
    if type(policy) is not es.ESPolicy or type(getattr(policy, "potential_net", None)) is not ICNNPotential:
        return None
    try:
        act = activation_from_config(policy.potential_net.activation.to_config())
        kmax, _, _ = potential_bounds(policy.potential_net, policy.stiffness, activation=act)
    except Exception:  # noqa: BLE001 - no registered factory, no bound: judged as a black box
        return None
    return float(kmax) if math.isfinite(kmax) and kmax > 0 else None


# ============================================================================ budget fields
budget_field("convexity", 100, 8, doc="convexity: hypothesis examples")
budget_field("cover", 24000, 4000, doc="convexity: covering samples (position, direction, stencil length)")
budget_field("minimum_at_goal", 60, 6, doc="minimum_at_goal: hypothesis examples")
budget_field("cover_minimum", 24000, 4000, doc="minimum_at_goal: covering positions (V_d > 0 off the goal)")
budget_field("damping_positive_definite", 60, 6, doc="damping_positive_definite: hypothesis examples")
budget_field("cover_damping", 65536, 8192, doc="damping_positive_definite: covering velocities (a 1 deg cone: 99 %)")
budget_field("action_structure", 60, 6, doc="action_structure: hypothesis examples")
budget_field("cover_action", 24000, 4000, doc="action_structure: covering (x, v) pairs (u = -grad V_d - D v)")
budget_field("radial_unboundedness", 40, 5, doc="radial_unboundedness: hypothesis examples")
budget_field("passivity", 60, 6, doc="passivity: hypothesis examples of the pointwise power balance")
budget_field("ledger", 8, 1, doc="passivity: hypothesis examples of the RK4 energy ledger")
budget_field("trajectories", 6, 4, unit="size", doc="passivity: trajectories per ledger example")
budget_field("steps", 100, 60, unit="size", doc="passivity: RK4 steps per ledger trajectory")
budget_field("cover_passivity", 24000, 4000, doc="passivity: covering (x, v) pairs of the pointwise power inequality")
budget_field("continuity", 16384, 2048, doc="gradient_continuity: covering segments")
budget_field("suspects", 128, 64, doc="gradient_continuity: segments bisected (largest gradient change per length)")
budget_field("bisections", 36, 30, unit="size", doc="gradient_continuity: bisections of each suspect segment")

#: the structural facts each condition is proved from (besides stock_structure, which every
#: proof needs; see verify.certificate)
_CONVEX = ("z_weights_nonnegative", "activation_declared_icnn", "activation_builtin")
_DAMPING = ("damping_eps_positive", "damping_d_min_positive")


# ============================================================================ checks
_CURVATURE_MEANING = (
    "; domain search: (kappa + rounding) / median |kappa| with kappa = (V(x+he) + V(x-he) - 2V(x)) / h^2 over a "
    "covering of |x| <= workspace refined by local search (curvature along e, N/m over N/m)"
)


@register("policy", "convexity", proof_needs=_CONVEX,
          budget=("convexity", "batch", "cover", "refine", "restarts", "refine_steps"), tolerance=TOLERANCES["convexity"],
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
                                             b.refine_steps, ctx.rng("convexity:domain"), TOLERANCES["convexity"],
                                             restarts=b.restarts)
        except PolicyEvaluationError as exc:
            return _falsifier_error(res, exc)
        res.margin_meaning += _CURVATURE_MEANING
        _merge_falsifier(res, fz, "domain_curvature", "negative curvature of V_d found by the domain search")
        lo, hi = fz["stencil_range_m"]
        _coverage(res, [cov.position_coverage(_positions(ctx), b.cover, "m", what="positions")], b.batch,
                  f"each position tests one random direction at a stencil length log-uniform in [{lo:.3g}, {hi:.3g}] m, "
                  f"then {fz['refined']} local searches from the worst and {fz['restarts']} from random starts")
    return res


_MINIMUM_DOMAIN_MEANING = "; domain search: the same positivity margin over a covering of |x| <= workspace"


@register("policy", "minimum_at_goal", proof_needs=("potential_centred", "activation_builtin"),
          budget=("minimum_at_goal", "batch", "cover_minimum", "refine", "restarts", "refine_steps"),
          tolerance=TOLERANCES["goal_value"],
          margin_meaning="value / gradient at the goal and positivity elsewhere", order=20)
def _run_minimum(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    ell = ctx.length_scale
    res = check_minimum_at_goal(ctx.policy, seed=ctx.seed, examples=b.minimum_at_goal, batch=b.batch,
                                length_scale=ell)
    if b.cover_minimum <= 0 or _dim(ctx) is None:
        return res
    g0n = float(res.details.get("goal", {}).get("|grad V(0)|", 0.0)) if isinstance(res.details.get("goal"), dict) else 0.0
    pos = _positions(ctx)

    def build(probe):
        sample, project, step = _ball_search(pos)

        def parts(X):
            V, G = probe.V(X), probe.G(X)
            return V, probe.energy_scale(X, V, G)

        def objective(X):
            V, E = parts(X)
            return positivity_margin(X, V, E, g0n, ell)

        def describe(X):
            V, E = parts(X)
            return {"x": X[0], "V(x)": float(V[0]), "E(x)": float(E[0]), "|x|_m": float(np.linalg.norm(X[0]))}

        return objective, sample, project, step, describe

    res = _domain_search(res, ctx, "minimum_at_goal", build, b.cover_minimum, "domain_positivity",
                         "V_d <= 0 away from the goal, found by the domain search", _MINIMUM_DOMAIN_MEANING)
    _coverage(res, [cov.position_coverage(pos, b.cover_minimum, "m", what="positions")], b.batch)
    return res


_DAMPING_DOMAIN_MEANING = "; domain search: the same margins over a covering of |v| <= max_speed"


@register("policy", "damping_positive_definite", proof_needs=_DAMPING,
          budget=("damping_positive_definite", "batch", "cover_damping", "refine", "restarts", "refine_steps"),
          tolerance=TOLERANCES["damping_ratio"], margin_meaning="lambda_min(D)/lambda_max(D) - tau dim; symmetry",
          order=30)
def _run_damping(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    res = check_damping_positive_definite(ctx.policy, seed=ctx.seed, examples=b.damping_positive_definite,
                                          batch=b.batch, velocity_scale=ctx.velocity_scale,
                                          max_speed=max(1e5, ctx.domain.max_speed / ctx.velocity_scale))
    if b.cover_damping <= 0 or _dim(ctx) is None:
        return res
    vel = _velocities(ctx)

    def build(probe):
        sample, project, step = _ball_search(vel)

        def objective(Vv):
            dm = damping_margins(probe.D(Vv))
            return np.minimum(dm["positive_definite"], dm["symmetric"])

        def describe(Vv):
            dm = damping_margins(probe.D(Vv))
            return {"v": Vv[0], "|v|": float(np.linalg.norm(Vv[0])), "lambda_min": float(dm["lambda"][0, 0]),
                    "lambda_max": float(dm["lambda"][0, -1]), "asymmetry": float(dm["asymmetry"][0])}

        return objective, sample, project, step, describe

    res = _domain_search(res, ctx, "damping_positive_definite", build, b.cover_damping, "domain_definite",
                         "D(v) not symmetric positive definite, found by the domain search", _DAMPING_DOMAIN_MEANING)
    _coverage(res, [cov.position_coverage(vel, b.cover_damping, "m/s", what="velocities"),
                    cov.direction_coverage(vel.dim, b.cover_damping)], b.batch)
    return res


_ACTION_DOMAIN_MEANING = ("; domain search: tol - |u + grad V_d + D v| / (|u| + |grad V_d| + |D v| + F + 1e-3 F_ref) "
                          "over a covering of |x| <= workspace x |v| <= max_speed")


@register("policy", "action_structure", proof_needs=(),
          budget=("action_structure", "batch", "cover_action", "refine", "restarts", "refine_steps"),
          tolerance=TOLERANCES["action"],
          margin_meaning="|u + grad V_d + D v| relative; gradient vs finite differences", order=40)
def _run_action(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    res = check_action_structure(ctx.policy, seed=ctx.seed, examples=b.action_structure, batch=b.batch,
                                 length_scale=ctx.length_scale, velocity_scale=ctx.velocity_scale)
    if b.cover_action <= 0 or _dim(ctx) is None:
        return res
    pos, vel = _positions(ctx), _velocities(ctx)
    dim = pos.dim

    def build(probe):
        sample, project, step = _state_pairs(pos, vel)
        F_ref = probe.reference_force(ctx.length_scale, ctx.velocity_scale, ctx.seed_for("action_structure:domain"))

        def terms(P):
            x, v = P[:, :dim], P[:, dim:]
            u, g = probe.U(x, v), probe.G(x)
            Dv = np.einsum("bij,bj->bi", probe.D(v), v)
            return x, v, u, g, Dv

        def objective(P):
            x, v, u, g, Dv = terms(P)
            return action_margin(u, g, Dv, probe.force_scale(x), F_ref)

        def describe(P):
            x, v, u, g, Dv = terms(P)
            return {"x": x[0], "v": v[0], "action": u[0], "-grad V - D v": -g[0] - Dv[0],
                    "residual": float(np.linalg.norm(u[0] + g[0] + Dv[0]))}

        return objective, sample, project, step, describe

    res = _domain_search(res, ctx, "action_structure", build, b.cover_action, "domain_action",
                         "the action is not -grad V_d - D(v) v, found by the domain search", _ACTION_DOMAIN_MEANING)
    _coverage(res, [cov.position_coverage(pos, b.cover_action, "m", what="positions"),
                    cov.position_coverage(vel, b.cover_action, "m/s", what="velocities (drawn independently)"),
                    cov.direction_coverage(dim, b.cover_action)], b.batch)
    return res


@register("policy", "radial_unboundedness", proof_needs=("stiffness_within_clamps", *_CONVEX),
          budget=("radial_unboundedness",), tolerance=TOLERANCES["positivity"],
          margin_meaning="V_d increasing along rays, positive slope, growth", order=50)
def _run_radial(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    res = check_radial_unboundedness(ctx.policy, seed=ctx.seed, examples=b.radial_unboundedness,
                                     length_scale=ctx.length_scale)
    if _dim(ctx) is None:
        return res
    rays = 16 * res.examples  # 16 rays per example, about 80 % uniform directions (the rest axes)
    dirs = cov.direction_coverage(int(ctx.policy.dim), int(0.8 * rays))
    text = (f"rays: {rays} directions (about 80 % uniform, the rest along the axes), radii log-spaced from "
            f"{1e-3 * ctx.length_scale:.3g} to {res.details.get('max_radius', 1e4):.3g} m"
            + (f"; {dirs['statement']}" if dirs["statement"] else ""))
    res.details["coverage"] = _plain({"confidence": cov.CONFIDENCE, "rays": rays, "parts": [dirs], "statement": text})
    return res


_PASSIVITY_DOMAIN_MEANING = ("; domain search: min(tol - v.(grad V_d + u) / (|v.grad V_d| + |v.u| + |v.D v|), "
                             "v.D.v / (|v| |D v|) + tol) over a covering of |x| <= workspace x |v| <= max_speed "
                             "(v.(grad V_d + u) = dV/dt - v.f for every gravity-compensated Lagrangian system)")


@register("policy", "passivity", proof_needs=(*_CONVEX, "potential_centred", *_DAMPING),
          budget=("passivity", "batch", "ledger", "trajectories", "steps", "cover_passivity", "refine", "restarts",
                  "refine_steps"), tolerance=TOLERANCES["power_identity"],
          margin_meaning="pointwise power identity and inequality, RK4 energy ledger and ledger inequality", order=60)
def _run_passivity(ctx: PolicyContext) -> CheckResult:
    b = ctx.budget
    res = check_passivity(ctx.policy, seed=ctx.seed, examples=b.passivity, batch=b.batch, ledger_examples=b.ledger,
                          trajectories=b.trajectories, steps=b.steps, length_scale=ctx.length_scale,
                          velocity_scale=ctx.velocity_scale)
    if b.cover_passivity <= 0 or _dim(ctx) is None:
        return res
    pos, vel = _positions(ctx), _velocities(ctx)
    dim = pos.dim

    def build(probe):
        sample, project, step = _state_pairs(pos, vel)

        def terms(P):
            x, v = P[:, :dim], P[:, dim:]
            u, g, D = probe.U(x, v), probe.G(x), probe.D(v)
            Dv = np.einsum("bij,bj->bi", D, v)
            gv, uv, vDv = np.sum(g * v, axis=-1), np.sum(u * v, axis=-1), np.sum(v * Dv, axis=-1)
            pm = power_margins(v, gv + uv, np.abs(gv) + np.abs(uv) + np.abs(vDv), vDv, Dv)
            return x, v, gv + uv, vDv, pm

        def objective(P):
            pm = terms(P)[-1]
            return np.minimum(pm["power_inequality"], pm["dissipation_nonnegative"])

        def describe(P):
            x, v, excess, vDv, pm = terms(P)
            return {"x": x[0], "v": v[0], "dV/dt - v.f": float(excess[0]), "v.D.v": float(vDv[0]),
                    "power_inequality_margin": float(pm["power_inequality"][0]),
                    "dissipation_margin": float(pm["dissipation_nonnegative"][0])}

        return objective, sample, project, step, describe

    res = _domain_search(res, ctx, "passivity", build, b.cover_passivity, "domain_power_inequality",
                         "energy injected (dV/dt > v.f) at a state found by the domain search", _PASSIVITY_DOMAIN_MEANING)
    _coverage(res, [cov.position_coverage(pos, b.cover_passivity, "m", what="positions"),
                    cov.position_coverage(vel, b.cover_passivity, "m/s", what="velocities (drawn independently)"),
                    cov.direction_coverage(dim, b.cover_passivity)], b.batch,
              f"plus {b.ledger} x {b.trajectories} RK4 ledger trajectories of {b.steps} steps")
    return res


_C1_MEANING = ("1 - rho / 0.1, rho = |grad V_d(hi) - grad V_d(lo)| (less rounding and, for a policy with a certified "
               "Lipschitz bound L of grad V_d, less L |hi - lo|) on a segment bisected `bisections` times over the "
               "change on the original segment (the `suspects` segments with the largest change per length against "
               "the median, after a local search climbing it); dimensionless")


@register("policy", "gradient_continuity", proof_needs=("activation_c1", "activation_builtin"),
          budget=("continuity", "suspects", "bisections", "refine", "restarts", "refine_steps"),
          tolerance=falsifier.RHO_MAX,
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
    lipschitz = certified_gradient_lipschitz(ctx.policy)
    try:
        fz = falsifier.falsify_gradient_continuity(probe.G, probe.dim, ctx.domain.workspace, b.continuity,
                                                   b.bisections, ctx.rng("gradient_continuity"), b.suspects,
                                                   lipschitz=lipschitz, refine=b.refine, restarts=b.restarts,
                                                   steps=b.refine_steps)
    except PolicyEvaluationError as exc:
        return CheckResult("gradient_continuity", False, -np.finfo(np.float64).max, falsifier.RHO_MAX, _C1_MEANING,
                           exc.state, probe.evaluations, time.perf_counter() - t0,
                           f"FAILED: the policy could not be evaluated: {exc}", {"error": str(exc)})
    m = fz["margin"]
    ce = fz["counterexample"]
    judged = "" if lipschitz is None else f", judged against the certified Lipschitz bound {lipschitz:.3g} N/m"
    if m >= 0:
        msg = "OK: no gradient jump in {} segments ({} bisected {} times{})".format(
            fz["segments"], fz["bisected"], b.bisections, judged)
    else:
        msg = ("FAILED: grad V_d jumps by {:.3g} N across a {:.2g} m segment at |x| = {:.3g} m (it changed by "
               "{:.3g} N over {:.2g} m{}): V_d is not C^1, the action is discontinuous".format(
                   ce["gradient_change_N"], ce["segment_m"], float(np.linalg.norm(ce["x"])),
                   ce["initial_gradient_change_N"], ce["initial_segment_m"], judged))
    details = {"sub_margins": {"gradient_jump": m}, "worst_criterion": "gradient_jump",
               "falsifier": {k: v for k, v in fz.items() if k != "counterexample"}}
    res = CheckResult("gradient_continuity", m >= 0, m, falsifier.RHO_MAX, _C1_MEANING, ce, fz["evaluations"],
                      time.perf_counter() - t0, msg, details)
    seg = cov.segment_coverage(_positions(ctx), b.continuity, fz["mean_segment_m"], tuple(fz["segment_range_m"]))
    _coverage(res, [seg], None, f"the {fz['bisected']} segments with the largest gradient change per length "
                                f"(after {fz['refined']} + {fz['restarts']} local searches) bisected {b.bisections} "
                                f"times: a crossed jump is found when it stands out from the smooth change")
    return res
