"""certify(policy) -> Certificate: run every registered policy check (hypothesis searches
and the domain falsifier) and, for an ESPolicy, the structural facts; collect margins,
counterexamples, evidence and one JSON form (with an optional controller section).

Check names (the API contract): "convexity", "minimum_at_goal",
"damping_positive_definite", "action_structure", "radial_unboundedness", "passivity",
"gradient_continuity".

Structural facts of an :class:`es_impedance.ESPolicy` (read from its construction) and the
check each belongs to. A *required* fact that fails fails its check; a non-required one
(stock_structure, activation_builtin, an undeclared C^1) only withholds the proof:

    stock_structure                  library's own ESPolicy/ICNN/damping   action_structure (proof only)
    activation_builtin               a built-in activation                 convexity (proof only)
    activation_c1                    activation declared C^1               gradient_continuity
    z_weights_nonnegative            effective z-weights >= 0              convexity
    activation_declared_icnn         activation declared convex, nondecr.  convexity
    activation_behaviour             declarations hold behaviourally       convexity
    stiffness_within_clamps          lo <= S <= hi, lo > 0                 radial_unboundedness
    potential_centred                no biases/offset, or re-centred       minimum_at_goal
    centring_consistent              Psi(x*) equals the recorded value     minimum_at_goal
    damping_eps_positive             eps > 0                               damping_positive_definite
    damping_d_min_positive           d_min > 0                             damping_positive_definite

Evidence: a check is "proof" when it passed, the policy is stock and every fact of
:data:`PROOF_NEEDS` for it holds; otherwise "search" (no counterexample in the stated
domain). ``Certificate.proved`` requires every condition proved.

Why one module of this length: the Certificate (its summaries, JSON form and report) and
:func:`certify`, which fills it, are one contract: every field certify writes is read
back here.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import es_impedance as es
from es_impedance._files import file_sha256

from . import registry
from .artefact import TrustedView
from .structure import derive_structure, structural_facts
from .budget import BUDGETS, Budget, Domain, arm_reach, resolve_budget
from .properties import TOLERANCES, CheckResult
from .registry import PolicyContext
from .registry import checks as registered_checks
from .results import plain as _plain
from .results import raised_result

__all__ = ["Budget", "BUDGETS", "Certificate", "certify", "structural_facts", "CERTIFICATE_VERSION", "PROTOCOL",
           "PROOF_NEEDS", "proof_needs", "file_sha256"]

#: format version of the certificate JSON (3: the artefact section, content bindings)
CERTIFICATE_VERSION = 3

#: the methods every policy object must have (the policy protocol)
PROTOCOL = ("dim", "potential", "potential_grad", "damping", "action")

def proof_needs() -> dict[str, tuple[str, ...]]:
    """Policy check name -> the structural facts it is proved from (besides
    ``stock_structure``, which every proof needs): derived from the check registry."""
    return registry.proof_needs("policy")


@dataclass
class Certificate:
    """The outcome of :func:`certify` (and, with a controller section, of
    ``python -m verify --robot``): one certificate, one JSON.

    Attributes:
        ok: every condition passed (policy checks and, if present, the controller's).
        checks: name -> :class:`CheckResult` of the policy checks.
        structural: for an ESPolicy, {"ok", "facts", "info", "activation_check"} (see
            :func:`structural_facts`); None for other policies (search evidence only).
        policy: type, dim, repr (and config for an ESPolicy).
        seed: the seed every search derives its own seed from (reproducible).
        budget: the evaluation counts used (named fields, plus "name").
        settings: length/velocity scales and the tolerances.
        domain: the stated search domain {"workspace_m", "max_speed_m_per_s", "source"}.
        seconds: total wall-clock time (s).
        controller: the controller section (:class:`verify.controller.ControllerCertificate`)
            or None.
        policy_sha256: SHA-256 of the policy file certified (None when certified in memory).
        artefact: what the certificate is about: {"subject": "canonical" | "object",
            "architecture", "architecture_sha256", "params_sha256", "num_params",
            "activation", "object": {"type", "canonical", "differences", ...},
            "policy_file_sha256"}; for a black box only "subject" and "object".
        library_version: es_impedance version that certified.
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
    domain: dict = field(default_factory=lambda: Domain().to_dict())
    controller: Any = None
    policy_sha256: str | None = None
    artefact: dict | None = None
    library_version: str = es.__version__
    version: int = CERTIFICATE_VERSION

    @property
    def subject(self) -> str:
        """"canonical" (the certificate is about the artefact: architecture + parameters;
        the object certified is exactly its canonical rebuild) or "object" (a black box or
        an object that differs from its rebuild: search evidence only)."""
        return (self.artefact or {}).get("subject", "object")

    # ------------------------------------------------------------------ summaries
    @property
    def policy_ok(self) -> bool:
        """Every policy condition passed and no policy check (of any kind) raised."""
        return all(c.passed for c in self.checks.values() if c.kind == "condition") and not any(
            c.raised for c in self.checks.values())

    @property
    def policy_proved(self) -> bool:
        """Every policy condition passed with evidence "proof"."""
        conds = [c for c in self.checks.values() if c.kind == "condition"]
        return bool(conds) and all(c.passed and c.evidence == "proof" for c in conds)

    @property
    def proved(self) -> bool:
        """True only when every condition passed with evidence "proof" (policy and, if
        present, controller section; diagnostics do not count)."""
        return self.policy_proved and (self.controller is None or self.controller.proved)

    @property
    def evaluations(self) -> int:
        """Policy evaluations of every search (the N of "searched: N evaluations")."""
        return int(sum(c.evaluations for c in self.checks.values()))

    @property
    def margins(self) -> dict[str, float]:
        """Check name -> worst margin (>= 0 passes)."""
        return {name: c.margin for name, c in self.checks.items()}

    @property
    def failed(self) -> list[str]:
        out = [name for name, c in self.checks.items() if (not c.passed and c.kind == "condition") or c.raised]
        if self.controller is not None:
            out += [f"controller.{n}" for n in self.controller.failed]
        return out

    @property
    def worst_counterexample(self) -> dict | None:
        """The counterexample of the failed policy check with the lowest margin (or, when
        all passed, of the check with the lowest margin): {"check", "margin", "state"}."""
        pool = [c for c in self.checks.values() if not c.passed] or list(self.checks.values())
        if not pool:
            return None
        worst = min(pool, key=lambda c: c.margin)
        return {"check": worst.name, "margin": worst.margin, "state": worst.counterexample}

    def status_line(self) -> str:
        """PROVED, PASSED (searched: N evaluations over the domain, seed s) or FAILED (names)."""
        if not self.ok:
            return f"FAILED ({', '.join(self.failed)})"
        if self.proved:
            return "PROVED"
        if self.policy_proved:  # the controller's sampled-data conditions are simulation evidence
            searched = [n for n, c in self.controller.checks.items() if c.kind == "condition" and c.evidence != "proof"]
            return (f"PASSED (policy PROVED; controller conditions searched/simulated: {', '.join(searched)}; "
                    f"seed {self.seed})")
        d = Domain.from_dict(self.domain)
        return (f"PASSED (searched: {self.evaluations} evaluations over {d.describe()}, seed {self.seed})")

    # ------------------------------------------------------------------ serialisation
    def to_dict(self, include_timings: bool = True) -> dict:
        """Plain-JSON-types dict; ``include_timings=False`` drops the wall-clock fields
        (the rest is reproducible for a given seed)."""
        out = {
            "version": self.version,
            "ok": self.ok,
            "proved": self.proved,
            "status": self.status_line(),
            "checks": {name: c.to_dict() for name, c in self.checks.items()},
            "structural": self.structural,
            "policy": self.policy,
            "policy_sha256": self.policy_sha256,
            "artefact": self.artefact,
            "library_version": self.library_version,
            "seed": self.seed,
            "budget": self.budget,
            "settings": self.settings,
            "domain": self.domain,
            "worst_counterexample": self.worst_counterexample,
            "controller": None if self.controller is None else self.controller.to_dict(),
            "seconds": self.seconds,
        }
        out = _plain(out)
        return out if include_timings else _without_timings(out)

    def to_json(self, indent: int | None = 2) -> str:
        """JSON string (strict: non-finite floats appear as the strings 'inf', '-inf')."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, data: dict) -> "Certificate":
        """Inverse of :meth:`to_dict`: ``from_dict(c.to_dict()).to_dict() == c.to_dict()``
        (ok, proved, every check and the controller section)."""
        if not isinstance(data, dict) or "checks" not in data or "seed" not in data:
            raise ValueError("certificate: expected a dict from Certificate.to_dict() (with 'checks' and 'seed')")
        ctrl = data.get("controller")
        if ctrl is not None:
            from .controller import ControllerCertificate

            ctrl = ControllerCertificate.from_dict(ctrl)
        checks_ = {k: CheckResult.from_dict(v) for k, v in data["checks"].items()}
        cert = cls(
            ok=bool(data["ok"]),
            checks=checks_,
            structural=data.get("structural"),
            policy=data.get("policy", {}),
            seed=int(data["seed"]),
            budget=data.get("budget", {}),
            settings=data.get("settings", {}),
            seconds=float(data.get("seconds", 0.0)),
            domain=data.get("domain") or Domain().to_dict(),
            controller=ctrl,
            policy_sha256=data.get("policy_sha256"),
            artefact=data.get("artefact"),
            library_version=str(data.get("library_version", "")),
            version=int(data.get("version", CERTIFICATE_VERSION)),
        )
        return cert

    @classmethod
    def from_json(cls, text: str) -> "Certificate":
        return cls.from_dict(json.loads(text))

    def attach_controller(self, controller_cert) -> None:
        """Join a controller section (ANDs ``ok``)."""
        self.controller = controller_cert
        self.ok = bool(self.policy_ok and controller_cert.ok)

    # ------------------------------------------------------------------ text
    def format(self, verbose: bool = False) -> str:
        """Readable multi-line report."""
        d = Domain.from_dict(self.domain)
        lines = [
            f"Certificate for {self.policy.get('repr', self.policy.get('type', '?'))}",
            f"  result: {self.status_line()}",
            f"  about: {self.describe_subject()}",
            f"  seed {self.seed}, budget {self.budget.get('name', '?')}, domain {d.describe()} ({d.source}), "
            f"{self.seconds:.2f} s",
            "  policy checks (PROVED = follows from the structure below; PASSED = searched, no counterexample found):",
        ]
        for c in self.checks.values():
            lines.append("    " + c.summary())
            if not c.passed or verbose:
                lines.append("        " + c.report_message())
        if self.structural is not None:
            status = "all required hold" if self.structural["ok"] else "FAILED"
            lines.append(f"  structural facts ({status}; yes = holds, no = does not hold, only withholds a proof):")
            for f in self.structural["facts"]:
                mark = "yes   " if f["ok"] else ("FAILED" if f.get("required", True) else "no    ")
                lines.append(f"    {mark} {f['name']:<32} -> {f['check']:<26} {f['detail']}")
        else:
            lines.append("  structural facts: none (not an ESPolicy; search evidence only)")
        w = self.worst_counterexample
        if w is not None and w["state"] is not None and (not self.policy_ok or verbose):
            label = "worst counterexample" if not self.policy_ok else "tightest case"
            lines.append(f"  {label} ({w['check']}, margin {w['margin']:.3e}):")
            lines.append("    " + json.dumps(w["state"], allow_nan=False)[:600])
        if self.controller is not None:
            lines.append(self.controller.format(verbose=verbose))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()

    def describe_subject(self) -> str:
        """One line: what this certificate is about."""
        a = self.artefact or {}
        if a.get("subject") == "canonical":
            where = f"file sha256 {a['policy_file_sha256'][:16]}..., " if a.get("policy_file_sha256") else ""
            return (f"the canonical artefact ({where}architecture sha256 {a['architecture_sha256'][:12]}..., "
                    f"parameters sha256 {a['params_sha256'][:12]}...; the object certified is exactly its rebuild)")
        diffs = (a.get("object") or {}).get("differences") or []
        return ("this object, as a black box (search evidence only)" + (
            f": it differs from the canonical ESPolicy of its artefact ({diffs[0]}"
            + (f"; +{len(diffs) - 1} more" if len(diffs) > 1 else "") + ")" if diffs else ""))

    # ------------------------------------------------------------------ bindings
    def bind_policy_file(self, path) -> None:
        """Record that this certificate is about the policy file at ``path``: its SHA-256,
        after checking that the file's architecture and parameters are exactly the certified
        ones (ValueError otherwise: the file is not what was certified)."""
        from .artefact import artefact_of

        sha = file_sha256(path)
        art = artefact_of(es.load_policy(path))
        a = self.artefact or {}
        if art is None or a.get("architecture_sha256") != art.architecture_sha256 \
                or a.get("params_sha256") != art.params_sha256:
            raise ValueError(f"{os.fspath(path)!r}: the file's policy is not the artefact this certificate is about")
        self.policy_sha256 = sha
        self.artefact = {**a, "policy_file_sha256": sha}

    def verify_against(self, policy_path=None, spec=None, robot=None) -> list[str]:
        """Re-check every binding of this certificate against artefacts on disk: the policy
        file's bytes (SHA-256) and its canonical architecture and parameters, the
        ControllerSpec's canonical JSON, and the robot model's content (its model file and
        every file it includes). Returns the list of problems (empty: every binding holds).
        ``robot`` defaults to the spec's robot."""
        from .binding import binding_problems

        return binding_problems(self, policy_path=policy_path, spec=spec, robot=robot)


# ============================================================================ certify
def _resolve_policy(policy: Any) -> tuple[Any, str | None]:
    """A path loads with es.load_policy; any other object must have the protocol."""
    if isinstance(policy, (str, os.PathLike)):
        path = os.fspath(policy)
        loaded = es.load_policy(path)
        return loaded, file_sha256(path)
    missing = [a for a in PROTOCOL if not hasattr(policy, a)]
    if missing:
        raise TypeError(
            f"policy: {type(policy).__name__} is not a policy (missing attributes: {', '.join(missing)}); expected an "
            f"object with {', '.join(PROTOCOL)} or a path to a policy file"
        )
    return policy, None


def _domain(workspace, max_speed, robot) -> Domain:
    source = "given"
    if workspace is None:
        if robot is not None:
            rob = robot if hasattr(robot, "pin_model") else es.load_robot(robot)  # name, RobotSpec, path
            if not hasattr(rob, "pin_model"):
                raise es.InvalidInputError(f"robot: expected a robot name or a RobotModel, got {robot!r}")
            workspace, source = arm_reach(rob), f"reach of {getattr(rob, 'name', 'the robot')}"
        else:
            workspace, source = Domain().workspace, "default"
    if max_speed is None:
        max_speed = Domain().max_speed
    try:
        return Domain(workspace, max_speed, source)
    except ValueError as exc:
        raise es.InvalidInputError(str(exc)) from None


def certify(
    policy: Any,
    seed: int = 0,
    *,
    budget: str | Budget = "default",
    workspace: float | None = None,
    max_speed: float | None = None,
    robot: Any = None,
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
    checks: tuple[str, ...] | None = None,
    progress=None,
) -> Certificate:
    """Verify a policy: every registered policy check (hypothesis searches and the domain
    falsifier, seeded from ``seed`` and each check's name: reproducible) and, for an
    :class:`es_impedance.ESPolicy`, its structural facts. Each check's evidence is "proof"
    when its condition follows from the structure (stock ESPolicy, facts in
    :data:`PROOF_NEEDS` hold) and the search found nothing, else "search".

    Args:
        policy: any object with dim, potential, potential_grad, damping, action
            (potential_hessian optional), or a path to a policy file (loaded with
            es.load_policy; its SHA-256 is recorded). It is only evaluated, never changed.
        seed: seed of every search (same seed, same certificate apart from timings).
        budget: "quick", "default", "thorough" or a :class:`Budget`.
        workspace: radius (m) of the searched error domain |x| <= workspace; default 1.5 m
            (a 7-DOF arm's reach), or the reach of ``robot`` when given.
        max_speed: largest searched speed |v| (m/s); default 1e4 m/s.
        robot: a robot name or RobotModel whose reach sets the default workspace.
        length_scale: the policy's length unit (m) for the tolerances (states drawn from
            ~1e-9 to 1e4 length_scale by the hypothesis searches).
        velocity_scale: the velocity unit (m/s).
        checks: a subset of the check names (default: all).
        progress: None or a function of one line (str), called as each check starts and
            ends (:func:`verify.registry.progress_line`; ``python -m verify`` prints them
            on stderr).

    Raises:
        TypeError: ``policy`` is neither a path nor an object with the protocol (the
            message names the missing attributes).
        InvalidInputError: a bad budget, scale, domain or check name.

    Calling certify inside your own ``@hypothesis.given`` test needs
    ``suppress_health_check=[HealthCheck.nested_given]`` on that test.
    """
    t0 = time.perf_counter()
    try:
        name, b = resolve_budget(budget)
    except ValueError as exc:
        raise es.InvalidInputError(str(exc)) from None
    for label, val in (("length_scale", length_scale), ("velocity_scale", velocity_scale)):
        if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise es.InvalidInputError(f"{label}: expected a finite number > 0, got {val!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise es.InvalidInputError(f"seed: expected an integer >= 0, got {seed!r}")
    domain = _domain(workspace, max_speed, robot)
    registered = {c.name: c for c in registered_checks("policy")}
    selected = tuple(registered) if checks is None else tuple(checks)
    unknown = [c for c in selected if c not in registered]
    if unknown:
        raise es.InvalidInputError(f"checks: unknown names {unknown}; known: {list(registered)}")
    policy, sha = _resolve_policy(policy)
    seed = int(seed)
    derived = derive_structure(policy, seed=seed, activation_examples=b.activation, workspace=domain.workspace,
                               max_speed=domain.max_speed)
    view = TrustedView(policy, None if derived is None else derived.canonical,
                       identical=derived is not None and derived.comparison.canonical)
    ctx = PolicyContext(view, seed, b, float(length_scale), float(velocity_scale), domain)
    results: dict[str, CheckResult] = {}
    todo = [spec for spec in registered.values() if spec.name in selected]
    for i, spec in enumerate(todo, 1):
        t1 = time.perf_counter()
        if progress is not None:
            progress(registry.progress_line("policy", i, len(todo), spec.name, None, t1 - t0))
        try:
            results[spec.name] = spec.function(ctx)
        except Exception as exc:  # noqa: BLE001 - a check that raised is an ERROR (never a pass), not a crash
            results[spec.name] = raised_result(spec.name, exc, time.perf_counter() - t1, spec.kind,
                                               spec.margin_meaning)
        ctx.results[spec.name] = results[spec.name]
        if progress is not None:
            t2 = time.perf_counter()
            # the search's outcome; the structure (applied after every check) may make it PROVED
            progress(registry.progress_line("policy", i, len(todo), spec.name,
                                            "searched: " + results[spec.name].status, t2 - t0, t2 - t1))
    structural = None if derived is None else derived.facts
    _apply_structure(results, structural)
    info = {"type": type(policy).__name__, "dim": _safe_dim(policy), "repr": _safe_repr(policy)}
    if derived is not None:
        info["config"] = _plain(derived.artefact.architecture)
        info["num_params"] = int(derived.artefact.params.size)
    budget_dict = {"name": name, **b.to_dict()}
    settings = {"length_scale": float(length_scale), "velocity_scale": float(velocity_scale),
                "tolerances": dict(TOLERANCES)}
    cert = Certificate(
        ok=False, checks=results, structural=structural, policy=_plain(info), seed=seed, budget=_plain(budget_dict),
        settings=_plain(settings), seconds=0.0, domain=domain.to_dict(), policy_sha256=sha,
        artefact=_artefact_section(policy, derived, sha),
    )
    cert.ok = cert.policy_ok and (structural is None or all(
        f["ok"] for f in structural["facts"] if f["required"] and f["check"] in results))
    cert.seconds = time.perf_counter() - t0
    return cert


def _artefact_section(policy: Any, derived, sha: str | None) -> dict:
    """The certificate's "artefact" section (see :class:`Certificate`)."""
    if derived is None:
        return _plain({"subject": "object", "policy_file_sha256": sha,
                       "object": {"type": type(policy).__name__, "canonical": False,
                                  "differences": [f"{type(policy).__name__} is not an ESPolicy (a black box)"]}})
    canonical = derived.canonical is not None and derived.comparison.canonical
    out = {"subject": "canonical" if canonical else "object", **derived.artefact.to_dict(),
           "object": {"type": type(policy).__name__, **derived.comparison.to_dict()},
           "policy_file_sha256": sha}
    if derived.canonical is not None and derived.canonical.needs_centering:
        c = derived.canonical.centering
        out["centering"] = {"offset": np.asarray(c.offset).tolist(), "value": float(c.value)}
    return _plain(out)


def _apply_structure(results: dict[str, CheckResult], structural: dict | None) -> None:
    """Required structural failures fail their check; evidence "proof" where the facts
    of :data:`PROOF_NEEDS` (and stock_structure) hold and the search passed."""
    for r in results.values():
        r.evidence = "search"
    if structural is None:
        return
    facts = {f["name"]: f for f in structural["facts"]}
    for f in structural["facts"]:
        if not f["ok"] and f["required"] and f["check"] in results:
            results[f["check"]].fail(f"structural: {f['name']}: {f['detail']}")
    stock = facts.get("stock_structure", {}).get("ok", False)
    needs_by_check = proof_needs()
    for name, r in results.items():
        needs = needs_by_check.get(name)
        if needs is None or not stock or not r.passed:
            continue
        if all(facts.get(n, {}).get("ok", False) for n in needs) and structural["ok"]:
            r.evidence = "proof"
            r.details["proof"] = ["stock_structure", *needs]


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


def __getattr__(name):
    if name == "PROOF_NEEDS":  # derived from the registry when read (plugins included)
        return proof_needs()
    raise AttributeError(f"module 'verify.certificate' has no attribute {name!r}")
