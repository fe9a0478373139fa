"""certify(policy) -> Certificate: run every behavioural check (and, for an ESPolicy, the
structural facts) and collect margins, counterexamples and a JSON form.

Check names (the API contract): "convexity", "minimum_at_goal",
"damping_positive_definite", "action_structure", "radial_unboundedness", "passivity".

Structural facts of an :class:`es_impedance.ESPolicy` (read from its construction, not
from behaviour) and the check that fails when a fact fails:

    z_weights_nonnegative            effective z-weights >= 0              convexity
    activation_declared_icnn         activation declared convex, nondecr.  convexity
    activation_behaviour             declarations hold behaviourally       convexity
    stiffness_within_clamps          lo <= S <= hi, lo > 0                 radial_unboundedness
    potential_centred                no biases/offset, or re-centred       minimum_at_goal
    centring_consistent              Psi(x*) equals the recorded value     minimum_at_goal
    damping_eps_positive             eps > 0                               damping_positive_definite
    damping_d_min_positive           d_min > 0                             damping_positive_definite

A structural failure fails its check (the reason is named in the check's message and
``details["failure_reasons"]``) in addition to whatever the behavioural search found.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

import es_impedance as es

from .properties import (
    CHECK_NAMES,
    TOLERANCES,
    CheckResult,
    _plain,
    check_action_structure,
    check_activation,
    check_convexity,
    check_damping_positive_definite,
    check_minimum_at_goal,
    check_passivity,
    check_radial_unboundedness,
)

__all__ = ["Budget", "BUDGETS", "Certificate", "certify", "structural_facts", "CERTIFICATE_VERSION"]

CERTIFICATE_VERSION = 1


@dataclass(frozen=True)
class Budget:
    """Hypothesis examples per check (each example evaluates a batch of states) and the
    sizes of the batches and simulations."""

    convexity: int = 100
    minimum_at_goal: int = 60
    damping_positive_definite: int = 60
    action_structure: int = 60
    radial_unboundedness: int = 40
    passivity: int = 60
    ledger: int = 8
    activation: int = 40
    batch: int = 64
    trajectories: int = 6
    steps: int = 100

    def scaled(self, factor: float) -> "Budget":
        """Every example count multiplied by ``factor`` (at least 1)."""
        counts = {f.name: max(1, int(round(getattr(self, f.name) * factor))) for f in fields(self)
                  if f.name not in ("batch", "trajectories", "steps")}
        return replace(self, **counts)


BUDGETS: dict[str, Budget] = {
    "quick": Budget(8, 6, 6, 6, 5, 6, 1, 5, 32, 4, 60),
    "default": Budget(),
    "thorough": Budget().scaled(10.0),
}


@dataclass
class Certificate:
    """The outcome of :func:`certify`.

    Attributes:
        ok: every check passed.
        checks: name -> :class:`CheckResult` for the six checks of the API contract.
        structural: for an ESPolicy, {"ok": bool, "facts": [fact dicts]} (see module
            docstring); None for other policies (behavioural evidence only).
        policy: type, dim, repr (and config for an ESPolicy).
        seed: the seed of every hypothesis search (the certificate is reproducible).
        budget: the example counts used.
        settings: length/velocity scales and the tolerances.
        seconds: total wall-clock time (s).
        version: certificate format version.
    """

    ok: bool
    checks: dict[str, CheckResult]
    structural: dict | None
    policy: dict
    seed: int
    budget: dict
    settings: dict
    seconds: float
    version: int = CERTIFICATE_VERSION

    # ------------------------------------------------------------------ summaries
    @property
    def margins(self) -> dict[str, float]:
        """Check name -> worst margin (>= 0 passes)."""
        return {name: c.margin for name, c in self.checks.items()}

    @property
    def failed(self) -> list[str]:
        return [name for name, c in self.checks.items() if not c.passed]

    @property
    def worst_counterexample(self) -> dict | None:
        """The counterexample of the failed check with the lowest margin (or, when all
        passed, of the check with the lowest margin): {"check", "margin", "state"}."""
        pool = [c for c in self.checks.values() if not c.passed] or list(self.checks.values())
        if not pool:
            return None
        worst = min(pool, key=lambda c: c.margin)
        return {"check": worst.name, "margin": worst.margin, "state": worst.counterexample}

    # ------------------------------------------------------------------ serialisation
    def to_dict(self, include_timings: bool = True) -> dict:
        """Plain-JSON-types dict; ``include_timings=False`` drops the wall-clock fields
        (the rest is reproducible for a given seed)."""
        checks = {name: c.to_dict() for name, c in self.checks.items()}
        out = {
            "version": self.version,
            "ok": self.ok,
            "checks": checks,
            "structural": self.structural,
            "policy": self.policy,
            "seed": self.seed,
            "budget": self.budget,
            "settings": self.settings,
            "worst_counterexample": self.worst_counterexample,
        }
        if include_timings:
            out["seconds"] = self.seconds
            return _plain(out)
        return _without_timings(_plain(out))

    def to_json(self, indent: int | None = 2) -> str:
        """JSON string (strict: non-finite floats appear as the strings 'inf', '-inf')."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, data: dict) -> "Certificate":
        return cls(
            ok=bool(data["ok"]),
            checks={k: CheckResult.from_dict(v) for k, v in data["checks"].items()},
            structural=data.get("structural"),
            policy=data.get("policy", {}),
            seed=int(data["seed"]),
            budget=data.get("budget", {}),
            settings=data.get("settings", {}),
            seconds=float(data.get("seconds", 0.0)),
            version=int(data.get("version", CERTIFICATE_VERSION)),
        )

    @classmethod
    def from_json(cls, text: str) -> "Certificate":
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------------ text
    def format(self, verbose: bool = False) -> str:
        """Readable multi-line report."""
        head = "PASSED" if self.ok else f"FAILED ({', '.join(self.failed)})"
        lines = [
            f"Certificate for {self.policy.get('repr', self.policy.get('type', '?'))}",
            f"  result: {head}   seed {self.seed}, budget {self.budget.get('name', '?')}, {self.seconds:.2f} s",
            "  checks (margin >= 0 passes):",
        ]
        for c in self.checks.values():
            lines.append("    " + c.summary())
            if not c.passed or verbose:
                lines.append("        " + c.message)
        if self.structural is not None:
            status = "ok" if self.structural["ok"] else "FAILED"
            lines.append(f"  structural facts ({status}):")
            for f in self.structural["facts"]:
                mark = "ok  " if f["ok"] else "FAIL"
                lines.append(f"    {mark} {f['name']:<32} -> {f['check']:<26} {f['detail']}")
        else:
            lines.append("  structural facts: none (not an ESPolicy; behavioural evidence only)")
        w = self.worst_counterexample
        if w is not None and w["state"] is not None and (not self.ok or verbose):
            label = "worst counterexample" if not self.ok else "tightest case"
            lines.append(f"  {label} ({w['check']}, margin {w['margin']:.3e}):")
            lines.append("    " + json.dumps(w["state"], allow_nan=False)[:600])
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()


# ============================================================================ structural
def _fact(name: str, check: str, ok: bool, detail: str, **values: Any) -> dict:
    return _plain({"name": name, "check": check, "ok": bool(ok), "detail": detail, "values": values})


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
    act = net.activation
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
    return _plain({"ok": all(f["ok"] for f in facts), "facts": facts, "info": info,
                   "activation_check": act_check.to_dict()})


# ============================================================================ certify
def certify(
    policy: Any,
    seed: int = 0,
    *,
    budget: str | Budget = "default",
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
    checks: tuple[str, ...] | None = None,
) -> Certificate:
    """Verify a policy: six behavioural checks (hypothesis searches seeded by ``seed``,
    reproducible) and, for an :class:`es_impedance.ESPolicy`, its structural facts.

    Args:
        policy: any object with dim, potential, potential_grad, damping, action
            (potential_hessian optional). It is only evaluated, never changed.
        seed: seed of every search (same seed, same certificate apart from timings).
        budget: "quick", "default", "thorough" or a :class:`Budget`.
        length_scale: the policy's length unit (m): states are drawn with magnitudes
            from ~1e-9 to 1e4 length_scale; the goal tolerance is 1e-6 length_scale.
        velocity_scale: the velocity unit (m/s): damping is probed up to 1e5 of it.
        checks: a subset of the check names (default: all six).

    Calling certify inside your own ``@hypothesis.given`` test needs
    ``suppress_health_check=[HealthCheck.nested_given]`` on that test.
    """
    t0 = time.perf_counter()
    if isinstance(budget, str):
        if budget not in BUDGETS:
            raise es.InvalidInputError(f"budget: expected one of {sorted(BUDGETS)} or a Budget, got {budget!r}")
        name, b = budget, BUDGETS[budget]
    elif isinstance(budget, Budget):
        name, b = "custom", budget
    else:
        raise es.InvalidInputError(f"budget: expected one of {sorted(BUDGETS)} or a Budget, got {type(budget).__name__}")
    for label, val in (("length_scale", length_scale), ("velocity_scale", velocity_scale)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise es.InvalidInputError(f"{label}: expected a finite number > 0, got {val!r}")
    selected = CHECK_NAMES if checks is None else tuple(checks)
    unknown = [c for c in selected if c not in CHECK_NAMES]
    if unknown:
        raise es.InvalidInputError(f"checks: unknown names {unknown}; known: {list(CHECK_NAMES)}")
    seed = int(seed)
    B = b.batch
    runners = {
        "convexity": lambda: check_convexity(policy, seed=seed, examples=b.convexity, batch=B, length_scale=length_scale),
        "minimum_at_goal": lambda: check_minimum_at_goal(policy, seed=seed, examples=b.minimum_at_goal, batch=B, length_scale=length_scale),
        "damping_positive_definite": lambda: check_damping_positive_definite(
            policy, seed=seed, examples=b.damping_positive_definite, batch=B, velocity_scale=velocity_scale),
        "action_structure": lambda: check_action_structure(
            policy, seed=seed, examples=b.action_structure, batch=B, length_scale=length_scale, velocity_scale=velocity_scale),
        "radial_unboundedness": lambda: check_radial_unboundedness(
            policy, seed=seed, examples=b.radial_unboundedness, length_scale=length_scale),
        "passivity": lambda: check_passivity(
            policy, seed=seed, examples=b.passivity, batch=B, ledger_examples=b.ledger,
            trajectories=b.trajectories, steps=b.steps, length_scale=length_scale, velocity_scale=velocity_scale),
    }
    results = {name_: runners[name_]() for name_ in selected}
    structural = structural_facts(policy, seed=seed, activation_examples=b.activation)
    if structural is not None:
        for f in structural["facts"]:
            if not f["ok"] and f["check"] in results:
                results[f["check"]].fail(f"structural: {f['name']}: {f['detail']}")
    info = {"type": type(policy).__name__, "dim": _safe_dim(policy), "repr": _safe_repr(policy)}
    if isinstance(policy, es.ESPolicy):
        info["config"] = _plain(policy.config())
        info["num_params"] = int(policy.num_params)
    budget_dict = {"name": name, **asdict(b)}
    settings = {"length_scale": float(length_scale), "velocity_scale": float(velocity_scale), "tolerances": dict(TOLERANCES)}
    return Certificate(
        ok=all(r.passed for r in results.values()) and (structural is None or all(
            f["ok"] for f in structural["facts"] if f["check"] in results)),
        checks=results,
        structural=structural,
        policy=_plain(info),
        seed=seed,
        budget=_plain(budget_dict),
        settings=_plain(settings),
        seconds=time.perf_counter() - t0,
    )


def _without_timings(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in ("seconds", "solve_time")}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def _safe_dim(policy: Any) -> int | None:
    try:
        return int(policy.dim)
    except Exception:  # noqa: BLE001
        return None


def _safe_repr(policy: Any) -> str:
    try:
        return repr(policy)[:300]
    except Exception:  # noqa: BLE001
        return type(policy).__name__
