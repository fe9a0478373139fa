"""Verification of Cartesian ES controllers on the real arm model.

``certify_controller(policy_or_controller, robot="yumi_right", rate=1000.0, seed=0)`` runs
the checks below and returns a :class:`ControllerCertificate`. verify never changes the
controller: probes that need another goal use a shallow copy.

Checks (name: what is checked; margin >= 0 passes, unit in ``margin_meaning``):

* ``pointwise_passivity``: at random (q, qdot, tau_ext) (seeded hypothesis search), with
  qddot = ABA(q, qdot, tau(q, qdot) + tau_ext) from Pinocchio,

      dV/dt = grad V_d . xdot + dV_rot/dt [+ posture, limits] + qdot^T M qddot
              + 1/2 qdot^T Mdot qdot,          Mdot = C + C^T (pin.computeCoriolisMatrix)

  (dV_rot/dt = k_rot w . vee(skew(R R*^T)); central differences of the controller's own
  potential_energy where a subclass overrides it), and the inequality
  dV/dt <= qdot^T tau_ext. Margin: (qdot^T tau_ext - dV/dt) / scale + tol, scale the sum
  of the magnitudes of the terms. Details: the worst relative deviation from the identity
  dV/dt = qdot^T tau_ext - xdot^T D xdot - w^T D_rot w - qdot^T D_q qdot.
* ``skew_symmetry``: Mdot - 2C skew-symmetric, Mdot from 4th-order central differences of
  crba along qdot, and Mdot = C + C^T.
* ``rotation_continuity``: goal rotations R* with R R*^T at angle pi -+ delta about random
  axes (same q, qdot = 0, goal position at the tool): the torque jump must be
  O(k_rot delta); a hemisphere (sign-flip) law jumps by ~2 k_rot |J_w^T n|.
* ``gravity_compensation``: structural (passivity_facts) and behavioural: with the goal at
  the current tool pose, qdot = 0 and no optional terms, tau(q, 0) = g(q) from Pinocchio.
* ``joint_damping``: D_q > 0 structurally, and behaviourally the power
  -qdot^T (tau(q, qdot) - tau(q, 0)) > 0 for qdot in the null space of J (self-motion).
* ``optional_terms``: each configured term (posture, joint limits, torque limits) reported
  as keeping or breaking passivity (controller.passivity_facts()); a projected posture fails.
* ``closed_loop_ledger``: MuJoCo, gravity on, at ``rate``, random passive environments
  (springs, walls, rigid obstacles, payload <= 0.5 kg): ledger margin
  min_t [H(0) + err(t) - H(t)] (J; err(t) the halving error estimate accumulated up to t,
  see es_impedance.closedloop.simulate) per run, at the given and at half the physics timestep; the
  worst is reported, with the largest energy gain max_t H(t) - H(0) and error estimate.
* ``free_motion_convergence``: from an offset start (<= 0.1 m, <= 0.3 rad), no environment:
  the storage never rises and has decreased by the end (what the proof implies for every
  correct controller, however soft). The final errors, the settling time and the slowest
  time constant predicted from the certified bounds are diagnostics (printed, in details).
* ``discrete_time``: the ledger at ``rate`` from ``Budget.rate_starts`` perturbed starts
  (the sampling-stress start at the goal with 0.2 m/s tool speed, then tool speeds 0.5,
  0.3, 0.1 m/s in seeded directions from the goal and from offset poses; the rate holds
  when every start holds), and a scan of sample rates from ``rate`` downwards (factor
  sqrt(2) down to min(min_rate, rate), then bisection) with the same starts at each rate:
  the lowest rate that holds and the highest that breaks (when ``rate`` itself breaks, the
  rates above it, x2, for one that holds). Any rate > 0 is accepted. Reported next to the
  analytic estimates from the certified stiffness bound: Nyquist sqrt(k_max / m_min) / pi
  and Colgate-Schenkel k_max / (2 b_min).
* ``torque_saturation``: saturation events (controller's torque limits) and actuator-range
  exceedances in the closed-loop runs; fails only when a run with saturation broke the ledger
  or a pointwise violation occurred at a saturated state.

The policy's certified bounds (verify.bounds.certified_bounds) are in ``cert.bounds``.

Why one module of this length: :func:`certify_controller` and the ControllerCertificate it
fills are one contract (every field it writes is read by the report and the reader).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np

from es_impedance.control.controller import CartesianESController
from es_impedance.exceptions import InvalidInputError

from .bounds import certified_bounds
from .results import CheckResult
from .results import plain as _plain
from .budget import resolve_budget
from .controller_base import TOLERANCES, ControllerCheckResult, count_arg, error_result, positive_float, power_balance
from .controller_closed_loop import (
    RateScan,
    check_closed_loop_ledger,
    check_discrete_time,
    check_free_motion,
    critical_rate_estimates,
    ledger_over_starts,
    perturbed_starts,
    predicted_time_constant,
    scan_sample_rates,
)
from .controller_structure import (
    check_gravity_compensation,
    check_joint_damping,
    check_optional_terms,
    check_pointwise_passivity,
    check_rotation_continuity,
    check_skew_symmetry,
)
from . import registry
from .registry import ControllerContext
from .registry import checks as registered_checks

__all__ = [
    "CONTROLLER_CHECK_NAMES",
    "ControllerCheckResult",
    "ControllerCertificate",
    "RateScan",
    "power_balance",
    "check_pointwise_passivity",
    "check_skew_symmetry",
    "check_rotation_continuity",
    "check_gravity_compensation",
    "check_joint_damping",
    "check_optional_terms",
    "check_closed_loop_ledger",
    "check_free_motion",
    "predicted_time_constant",
    "check_discrete_time",
    "scan_sample_rates",
    "perturbed_starts",
    "ledger_over_starts",
    "critical_rate_estimates",
    "certify_controller",
    "add_controller_section",
]



@dataclass
class ControllerCertificate:
    """Result of :func:`certify_controller`. ``ok`` iff every condition passed and no check
    raised (diagnostics are reported, not counted, unless their code raised: then they are
    an ERROR and the certificate fails); ``proved`` iff every condition passed with evidence
    "proof". ``spec`` is the ControllerSpec dict the certified controller was built from
    (None when a controller object was given)."""

    ok: bool
    robot: str
    rate: float
    seed: int
    checks: dict[str, CheckResult]
    bounds: dict | None
    facts: dict
    controller: dict
    seconds: float
    spec: dict | None = None
    binding: dict | None = None

    @property
    def proved(self) -> bool:
        conds = [c for c in self.checks.values() if c.kind == "condition"]
        return bool(conds) and self.ok and all(c.evidence == "proof" for c in conds)

    def to_dict(self) -> dict:
        return _plain({
            "ok": self.ok, "proved": self.proved, "robot": self.robot, "rate_hz": self.rate, "seed": self.seed,
            "checks": {k: v.to_dict() for k, v in self.checks.items()},
            "bounds": self.bounds, "facts": self.facts, "controller": self.controller, "spec": self.spec,
            "binding": self.binding, "seconds": self.seconds,
        })

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerCertificate":
        return cls(ok=bool(data["ok"]), robot=str(data["robot"]), rate=float(data["rate_hz"]), seed=int(data["seed"]),
                   checks={k: CheckResult.from_dict(v) for k, v in data["checks"].items()},
                   bounds=data.get("bounds"), facts=data.get("facts", {}), controller=data.get("controller", {}),
                   seconds=float(data.get("seconds", 0.0)), spec=data.get("spec"), binding=data.get("binding"))

    def to_json(self, **kwargs) -> str:
        kwargs.setdefault("indent", 2)
        return json.dumps(self.to_dict(), **kwargs)

    @property
    def failed(self) -> list[str]:
        """The conditions that failed and every check (diagnostics too) whose code raised."""
        return [k for k, c in self.checks.items() if (not c.passed and c.kind == "condition") or c.raised]

    def format(self, verbose: bool = False) -> str:
        """Readable multi-line report (verbose: every check's details too)."""
        head = ("PROVED" if self.proved else "PASSED (searched and simulated)") if self.ok else \
            f"FAILED ({', '.join(self.failed)})"
        lines = [f"Controller certificate: {head}  (robot {self.robot}, rate {self.rate:g} Hz, seed {self.seed}, "
                 f"{self.seconds:.1f} s)",
                 "  conditions (decide pass/fail; PROVED = follows from the law's structure, PASSED = searched or "
                 "simulated, N/A = does not apply):"]
        conds = [c for c in self.checks.values() if c.kind == "condition"]
        diags = [c for c in self.checks.values() if c.kind != "condition"]
        for group in (conds, diags):
            if group is diags and diags:
                lines.append("  diagnostics (measured and reported, do not decide; PASSED = the criterion every correct "
                             "controller meets):")
            for c in group:
                lines.append("    " + c.summary())
                lines.append("        " + c.report_message())
                if verbose or not c.passed:
                    lines.append("        margin: " + c.margin_meaning)
                    if c.counterexample is not None:
                        lines.append("        counterexample: " + json.dumps(c.counterexample, allow_nan=False)[:600])
                if verbose:
                    lines.append("        details: " + json.dumps(c.details, allow_nan=False)[:1200])
        f = self.facts
        lines.append("  structural facts: gravity compensation {}, D_q > 0 {}, posture {}, joint limits {}, "
                     "torque limits {}".format(f.get("gravity_compensation"), f.get("joint_damping_positive"),
                                               {None: "none", True: "unprojected (keeps)", False: "projected (breaks)"}
                                               .get(f.get("posture"), f.get("posture")),
                                               "none" if f.get("joint_limits") is None else "potential (keeps)",
                                               f.get("torque_limits") or "none"))
        if self.bounds:
            b = self.bounds
            lines.append(
                "  certified bounds: stiffness <= {:.4g} N/m (>= {:.4g}), |grad Psi| <= {:.4g} N, damping in "
                "[{:.4g}, {:.4g}] N s/m".format(b["stiffness_max"], b["stiffness_min"], b["potential_force_max"],
                                                b["damping_min"], b["damping_max"]))
        dt = self.checks.get("discrete_time")
        if dt is not None and "scan" in dt.details:
            s = dt.details["scan"]
            br = s.get("breaking_rate_hz")
            e = s["estimates"]
            low = s.get("lowest_holding_rate_hz")
            if low is None and s.get("holding_above_hz") is not None:
                low = s["holding_above_hz"]
            lines.append(
                "  rate scan ({} perturbed starts per rate, simulated): ledger breaks at {} (lowest rate "
                "holding {}; the simulation decides); analytic estimates only (translational spring at the tool, not simulated): Nyquist "
                "{:.4g} Hz, Colgate {:.4g} Hz (certified k = {:.4g} N/m), {:.4g} / {:.4g} Hz "
                "(sampled k = {:.4g} N/m)".format(
                    len(s.get("starts", [])) or 1,
                    "no rate >= {:g} Hz".format(s.get("min_rate_hz", 0.0)) if br is None else f"{br:.4g} Hz",
                    "-" if low is None else f"{low:.4g} Hz",
                    _num(e["nyquist_rate_certified_hz"]), _num(e["colgate_rate_certified_hz"]),
                    _num(e["stiffness_certified_N_per_m"]), _num(e["nyquist_rate_sampled_hz"]),
                    _num(e["colgate_rate_sampled_hz"]), _num(e["stiffness_sampled_N_per_m"])))
            sd = (s.get("stated_divergence") or {}).get("sampled_data") or {}
            if sd:
                lines.append("  sampled-data condition at {:g} Hz (joint space, every gain): b + a / 2 = {:.3g} "
                             "(bound {:g}, diverges at 2), worst joint {!r}: c dt / m = {:.3g}; needs >= {:.0f} Hz"
                             .format(self.rate, sd["value"], sd["bound"], sd["joint"], sd["c_dt_over_m"],
                                     sd["required_rate_hz"]))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("inf")



#: checks whose results another check reads (derived from the registry)
def controller_check_names() -> tuple[str, ...]:
    return registry.check_names("controller")


# ============================================================================ entry point
def _as_controller(policy_or_controller, robot, controller_kwargs):
    if isinstance(policy_or_controller, CartesianESController):
        c = policy_or_controller
        if robot is not None and isinstance(robot, str) and robot != c.robot.name:
            raise InvalidInputError(
                f"robot: the controller runs on {c.robot.name!r}, got robot={robot!r}")
        return c, None
    from es_impedance.control.spec import ControllerSpec

    if isinstance(policy_or_controller, ControllerSpec):
        raise InvalidInputError("policy: a ControllerSpec needs the policy too: certify_controller(policy, spec=spec)")
    if getattr(policy_or_controller, "dim", None) != 3:
        raise InvalidInputError(
            "policy: expected a CartesianESController or a translational policy with dim 3, got "
            f"{type(policy_or_controller).__name__} with dim {getattr(policy_or_controller, 'dim', None)!r}")
    model = robot if hasattr(robot, "pin_model") else None  # an already loaded RobotModel
    if model is not None:
        robot = getattr(model, "spec", None) or model.name
    try:
        spec = ControllerSpec(robot="yumi_right" if robot is None else robot, **(controller_kwargs or {}))
    except TypeError as exc:
        raise InvalidInputError(f"controller_kwargs: {exc} (ControllerSpec fields)") from None
    return spec.build(policy_or_controller, robot=model), spec


def certify_controller(
    policy,
    robot=None,
    rate: float | None = None,
    seed: int = 0,
    *,
    spec=None,
    controller_kwargs: dict | None = None,
    checks=None,
    budget="default",
    examples: int | None = None,
    runs: int | None = None,
    duration: float | None = None,
    convergence_duration: float | None = None,
    scan: bool = True,
    min_rate: float = 20.0,
    progress=None,
) -> ControllerCertificate:
    """Run the registered controller checks and return a :class:`ControllerCertificate`.

    Args:
        policy: an ESPolicy of dim 3 (built into a controller by ``spec`` or by
            ControllerSpec(robot, **controller_kwargs)) or a CartesianESController (used as is).
        robot: robot name or RobotSpec/RobotModel; default "yumi_right" for a policy and the
            controller's own robot for a controller (a different name given with a
            controller is an error).
        rate: controller sample rate (Hz) for the closed-loop checks (default: the spec's
            rate, else 1000; ``es-impedance yumi`` runs its controller at 500 Hz, 2
            virtual-model substeps per 4 ms EGM period).
        seed: every check's seed derives from it and the check's name.
        spec: an :class:`es_impedance.control.spec.ControllerSpec` (what will run): the
            certificate records its dict.
        checks: subset of the registered controller check names (default all).
        budget: "quick", "default", "thorough" or a Budget (controller_examples, runs,
            duration, convergence_duration); ``examples``, ``runs``, ``duration``,
            ``convergence_duration`` override single fields.
        scan, min_rate: the sample-rate scan of discrete_time.
        progress: None or a function of one line (str), called as each check starts and
            ends (:func:`verify.registry.progress_line`).
    """
    t0 = time.perf_counter()
    _, b = resolve_budget(budget)
    over = {k: v for k, v in (("controller_examples", examples), ("runs", runs), ("duration", duration),
                              ("convergence_duration", convergence_duration)) if v is not None}
    if "controller_examples" in over:
        over["controller_examples"] = count_arg(over["controller_examples"], "examples")
    if "runs" in over:
        over["runs"] = count_arg(over["runs"], "runs")
    for k in ("duration", "convergence_duration"):
        if k in over:
            over[k] = positive_float(over[k], k, unit="s")
    b = b.replace(**over)
    seed = count_arg(seed, "seed", 0)
    min_rate = positive_float(min_rate, "min_rate", unit="Hz")
    names = controller_check_names()
    wanted = names if checks is None else tuple(checks)
    unknown = [c for c in wanted if c not in names]
    if unknown:
        raise InvalidInputError(f"checks: unknown check names {unknown}; known: {', '.join(names)}")
    if spec is not None:
        from es_impedance.control.spec import ControllerSpec

        if not isinstance(spec, ControllerSpec):
            raise InvalidInputError(f"spec: expected a ControllerSpec, got {type(spec).__name__}")
        if isinstance(policy, CartesianESController):
            raise InvalidInputError("spec: give the policy (the spec builds the controller), not a controller")
        if robot is not None and not (isinstance(robot, str) and robot == spec.robot):
            named = robot if isinstance(robot, str) else getattr(robot, "name", type(robot).__name__)
            raise InvalidInputError(f"robot, spec: conflicting arms: robot={named!r} but the spec describes "
                                    f"{spec.robot_name!r}; give the spec alone (it names its robot)")
        if controller_kwargs:
            raise InvalidInputError("controller_kwargs, spec: give the spec alone (it holds the controller's settings)")
        controller = spec.build(policy)
    else:
        controller, spec = _as_controller(policy, robot, controller_kwargs)
    if rate is None:
        rate = spec.rate if spec is not None else 1000.0
    rate = positive_float(rate, "rate", unit="Hz")
    run_set = set(wanted)
    deps = registry.depends("controller")
    for w in wanted:
        run_set.update(deps.get(w, ()))
    ctx = ControllerContext(controller, rate, int(seed), b)
    ctx.options = {"scan": bool(scan), "min_rate": min_rate}
    todo = [cs for cs in registered_checks("controller") if cs.name in run_set]
    for i, cs in enumerate(todo, 1):
        t1 = time.perf_counter()
        if progress is not None:
            progress(registry.progress_line("controller", i, len(todo), cs.name, None, t1 - t0))
        try:
            res = cs.function(ctx)
        except Exception as exc:  # noqa: BLE001 - a controller that raises is a finding, not a crash
            res = error_result(cs.name, exc, t1, cs.margin_meaning)
        res.kind = cs.kind
        if not res.margin_meaning:
            res.margin_meaning = cs.margin_meaning
        ctx.results[cs.name] = res
        if progress is not None:
            t2 = time.perf_counter()
            progress(registry.progress_line("controller", i, len(todo), cs.name, res.status, t2 - t0, t2 - t1))
    out = {k: v for k, v in ctx.results.items() if k in wanted}
    try:
        bounds = certified_bounds(controller.policy).to_dict()
    except Exception:  # noqa: BLE001 - a policy without ICNN weights has no certified bounds
        bounds = None
    info = {
        "class": type(controller).__name__, "rot_stiffness": controller.rot_stiffness,
        "rot_damping": controller.rot_damping, "joint_damping": controller.joint_damping,
        "goal_position": controller.goal_position, "goal_rotation": controller.goal_rotation,
    }
    # a check whose code raised never passes: a diagnostic that raised fails the certificate too
    ok = all(c.passed for c in out.values() if c.kind == "condition") and not any(c.raised for c in out.values())
    from .binding import controller_binding

    try:
        binding = controller_binding(spec, controller.robot)
    except Exception as exc:  # noqa: BLE001 - a model whose files cannot be read cannot be bound
        binding = {"spec_sha256": None, "robot": None, "error": f"{type(exc).__name__}: {exc}"}
    return ControllerCertificate(ok, controller.robot.name, rate, int(seed), out, bounds,
                                 _plain(controller.passivity_facts()), _plain(info), time.perf_counter() - t0,
                                 None if spec is None else spec.to_dict(), _plain(binding))


def add_controller_section(report, policy, robot=None, rate: float | None = None, seed: int = 0,
                           **kwargs) -> ControllerCertificate:
    """Run :func:`certify_controller` and join it to a policy certificate: a
    :class:`verify.Certificate` (``attach_controller``) or its dict (adds
    ``report["controller"]`` and ANDs ``report["ok"]``). Returns the ControllerCertificate."""
    cert = certify_controller(policy, robot=robot, rate=rate, seed=seed, **kwargs)
    if isinstance(report, dict):
        report["controller"] = cert.to_dict()
        report["ok"] = bool(report.get("ok", True)) and cert.ok
    else:
        report.attach_controller(cert)
    return cert


def __getattr__(name):
    if name == "CONTROLLER_CHECK_NAMES":
        return controller_check_names()
    if name == "DEPENDS":
        return registry.depends("controller")
    raise AttributeError(f"module 'verify.controller' has no attribute {name!r}")

