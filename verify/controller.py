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
  see es_impedance.simulation) per run, at the given and at half the physics timestep; the
  worst is reported, with the largest energy gain max_t H(t) - H(0) and error estimate.
* ``free_motion_convergence``: from an offset start (<= 0.1 m, <= 0.3 rad), no environment:
  the storage never rises and has decreased by the end (what the proof implies for every
  correct controller, however soft). The final errors, the settling time and the slowest
  time constant predicted from the certified bounds are diagnostics (printed, in details).
* ``discrete_time``: the ledger at ``rate`` in a sampling-stress run (start at the goal with
  0.2 m/s tool speed), and a downward scan of sample rates (factor sqrt(2), then bisection)
  for the highest rate at which the ledger breaks, compared with estimates from the
  certified stiffness bound: Nyquist sqrt(k_max / m_min) / pi and Colgate-Schenkel
  k_max / (2 b_min).
* ``torque_saturation``: saturation events (controller's torque limits) and actuator-range
  exceedances in the closed-loop runs; fails only when a run with saturation broke the ledger
  or a pointwise violation occurred at a saturated state.

The policy's certified bounds (verify.bounds.certified_bounds) are in ``cert.bounds``.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field, fields

import hypothesis
import numpy as np
import pinocchio as pin
from hypothesis import HealthCheck, Phase, Verbosity, given, settings
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.cartesian import CartesianESController, limit_excess, rotation_error
from es_impedance.passive import random_environment, tool_geometry_center
from es_impedance.exceptions import ESImpedanceError, InvalidInputError
from es_impedance.simulation import default_timestep, simulate

from .bounds import certified_bounds, sampled_extremes
from .budget import BUDGETS, Budget, resolve_budget
from .registry import ControllerContext, register
from .registry import checks as registered_checks
from .results import CheckResult
from .results import plain as _plain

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
    "critical_rate_estimates",
    "certify_controller",
    "add_controller_section",
]


#: Tolerances (relative unless a unit is given).
TOLERANCES = {
    "power": 1e-8,  # pointwise: dV/dt <= supply + tol * scale
    "power_fd": 1e-6,  # same, where dV/dt of a potential comes from central differences
    "skew": 1e-6,  # |Mdot_fd - (C + C^T)| and |N + N^T| relative to |M| |qdot| (+ fd noise)
    "rotation_lipschitz": 10.0,  # allowed |dtau| / (k_rot ||J_w|| 2 delta)
    "gravity": 1e-6,  # |tau(q, 0) - g(q)| <= tol (|g| + 1 N m)
    "null_damping": 1e-9,  # N m s/rad: min power / |qdot|^2 in the null space
}


# ============================================================================ results
_BIG = float(np.finfo(np.float64).max)

#: the one result type (kept under its old name for callers)
ControllerCheckResult = CheckResult


def positive_float(value, name: str, unit: str = "") -> float:
    """A finite float > 0, else InvalidInputError naming ``name``."""
    u = f" ({unit})" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"{name}: expected a finite number > 0{u}, got {value!r}")
    f = float(value)
    if not (math.isfinite(f) and f > 0):
        raise InvalidInputError(f"{name}: expected a finite number > 0{u}, got {value!r}")
    return f


@dataclass
class ControllerCertificate:
    """Result of :func:`certify_controller`. ``ok`` iff every condition passed (diagnostics
    are reported, not counted); ``proved`` iff every condition passed with evidence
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

    @property
    def proved(self) -> bool:
        conds = [c for c in self.checks.values() if c.kind == "condition"]
        return bool(conds) and self.ok and all(c.evidence == "proof" for c in conds)

    def to_dict(self) -> dict:
        return _plain({
            "ok": self.ok, "proved": self.proved, "robot": self.robot, "rate_hz": self.rate, "seed": self.seed,
            "checks": {k: v.to_dict() for k, v in self.checks.items()},
            "bounds": self.bounds, "facts": self.facts, "controller": self.controller, "spec": self.spec,
            "seconds": self.seconds,
        })

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerCertificate":
        return cls(ok=bool(data["ok"]), robot=str(data["robot"]), rate=float(data["rate_hz"]), seed=int(data["seed"]),
                   checks={k: CheckResult.from_dict(v) for k, v in data["checks"].items()},
                   bounds=data.get("bounds"), facts=data.get("facts", {}), controller=data.get("controller", {}),
                   seconds=float(data.get("seconds", 0.0)), spec=data.get("spec"))

    def to_json(self, **kwargs) -> str:
        kwargs.setdefault("indent", 2)
        return json.dumps(self.to_dict(), **kwargs)

    @property
    def failed(self) -> list[str]:
        return [k for k, c in self.checks.items() if not c.passed and c.kind == "condition"]

    def format(self, verbose: bool = False) -> str:
        """Readable multi-line report (verbose: every check's details too)."""
        head = ("PROVED" if self.proved else "OK (searched and simulated)") if self.ok else \
            f"FAILED ({', '.join(self.failed)})"
        lines = [f"Controller certificate: {head}  (robot {self.robot}, rate {self.rate:g} Hz, seed {self.seed}, "
                 f"{self.seconds:.1f} s)",
                 "  conditions (decide pass/fail; evidence proof = follows from the law's structure):"]
        conds = [c for c in self.checks.values() if c.kind == "condition"]
        diags = [c for c in self.checks.values() if c.kind != "condition"]
        for group in (conds, diags):
            if group is diags and diags:
                lines.append("  diagnostics (measured and reported; pass = the criterion every correct controller meets):")
            for c in group:
                lines.append("    " + c.summary())
                lines.append("        " + c.message)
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
            lines.append(
                "  rate scan: ledger breaks at {} (lowest rate holding {}); estimates: Nyquist {:.4g} Hz, "
                "Colgate {:.4g} Hz (certified k = {:.4g} N/m), {:.4g} / {:.4g} Hz (sampled k = {:.4g} N/m)".format(
                    "no rate >= {:g} Hz".format(s.get("min_rate_hz", 0.0)) if br is None else f"{br:.4g} Hz",
                    "-" if s.get("lowest_holding_rate_hz") is None else f"{s['lowest_holding_rate_hz']:.4g} Hz",
                    _num(e["nyquist_rate_certified_hz"]), _num(e["colgate_rate_certified_hz"]),
                    _num(e["stiffness_certified_N_per_m"]), _num(e["nyquist_rate_sampled_hz"]),
                    _num(e["colgate_rate_sampled_hz"]), _num(e["stiffness_sampled_N_per_m"])))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("inf")


def _result(name, passed, margin, meaning, message, t0, counterexample=None, **details) -> CheckResult:
    tol = details.get("tolerance", 0.0)
    return CheckResult(name=name, passed=passed, margin=margin, tolerance=tol if isinstance(tol, (int, float)) else 0.0,
                       margin_meaning=meaning, counterexample=counterexample,
                       evaluations=int(details.get("samples", 0) or 0) if isinstance(details.get("samples", 0), (int, np.integer)) else 0,
                       seconds=time.perf_counter() - t0, message=message, details=details)


def _error_result(name: str, exc: Exception, t0: float, meaning: str = "") -> CheckResult:
    return _result(name, False, -_BIG, meaning, f"FAILED: the controller raised {type(exc).__name__}: {exc}", t0,
                   error=f"{type(exc).__name__}: {exc}")


def _settings(examples: int) -> settings:
    return settings(max_examples=max(int(examples), 1), database=None, deadline=None, derandomize=False,
                    phases=(Phase.generate, Phase.target), suppress_health_check=list(HealthCheck),
                    verbosity=Verbosity.quiet, print_blob=False, report_multiple_bugs=False)


# ============================================================================ helpers
def _robot(controller):
    return controller.robot


def _overridden(controller, name: str) -> bool:
    return getattr(type(controller), name) is not getattr(CartesianESController, name)


def _probe_copy(controller, goal_p=None, goal_R=None, strip=False):
    """Shallow copy of the controller (the original is never changed), optionally with
    another goal and without optional terms."""
    c = copy.copy(controller)
    if strip:
        c.posture = None
        c.joint_limits = None
        c.torque_limits = None
    if goal_p is not None:
        c.goal_position = np.array(goal_p, dtype=np.float64)
    if goal_R is not None:
        c.goal_rotation = np.array(goal_R, dtype=np.float64)
    return c


def _count(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _random_q(rng: np.random.Generator, robot, shrink: float = 0.02) -> np.ndarray:
    span = robot.upper - robot.lower
    return rng.uniform(robot.lower + shrink * span, robot.upper - shrink * span)


def _potential_rate_fd(controller, q: np.ndarray, qdot: np.ndarray, step: float = 1e-4) -> float:
    """d/dt potential_energy(q(t)) along qdot by 4th-order central differences."""
    n = float(np.linalg.norm(qdot))
    if n == 0.0:
        return 0.0
    u = qdot / n
    V = [float(controller.potential_energy(q + s * step * u)) for s in (-2, -1, 1, 2)]
    return n * (V[0] - 8 * V[1] + 8 * V[2] - V[3]) / (12 * step)


def power_balance(controller, q, qdot, tau_ext) -> dict:
    """Exact storage rate of the closed loop on the controller's Pinocchio model.

    Returns a dict (W): dVdt, supply = qdot^T tau_ext, dissipation
    (xdot^T D xdot + w^T D_rot w + qdot^T D_q qdot), predicted = supply - dissipation,
    scale (sum of magnitudes of the terms), kinetic (d/dt 1/2 qdot^T M qdot), potential
    (d/dt of the controller potential), potential_fd (central differences of
    potential_energy), method ("analytic" | "finite_difference"), saturated (bool).
    """
    robot = _robot(controller)
    q = robot.check_q(q, "q")
    qdot = robot.check_q(qdot, "qdot")
    tau_ext = robot.check_q(tau_ext, "tau_ext")
    m, d = robot.pin_model, robot.pin_model.createData()
    tau = np.asarray(controller.torque(q, qdot), dtype=np.float64)
    qdd = pin.aba(m, d, q, qdot, tau + tau_ext).copy()
    M = robot.mass_matrix(q)
    C = robot.coriolis_matrix(q, qdot)
    Mqdd = float(qdot @ M @ qdd)
    half_Mdot = 0.5 * float(qdot @ (C + C.T) @ qdot)
    kinetic = Mqdd + half_Mdot
    J = robot.jacobian(q)
    p, R = robot.forward_kinematics(q)
    xdot, w = J[:3] @ qdot, J[3:] @ qdot
    pot_terms = []
    analytic_ok = not (_overridden(controller, "potential_energy") or _overridden(controller, "rotational_potential"))
    fd = _potential_rate_fd(controller, q, qdot)
    if analytic_ok:
        ks = getattr(controller, "stiffness_scale", 1.0)  # the tank's stiffness scale (es_impedance.tank)
        g = controller.policy.potential_grad(p - controller.goal_position)
        pot_terms.append(ks * float(g @ xdot))
        pot_terms.append(ks * controller.rot_stiffness * float(w @ rotation_error(R, controller.goal_rotation)))
        post = controller.posture
        if post is not None and not post.projected:
            pot_terms.append(float((post.stiffness * (q - post.q_ref)) @ qdot))
        lim = controller.joint_limits
        if lim is not None:
            below, above = limit_excess(q, robot.lower, robot.upper, lim.margin)
            pot_terms.append(float((lim.stiffness * (above - below)) @ qdot))
        potential = float(sum(pot_terms))
        method = "analytic"
    else:
        potential = fd
        pot_terms.append(fd)
        method = "finite_difference"
    D = controller.policy.damping(xdot)
    diss = float(xdot @ D @ xdot + w @ controller.rot_damping @ w + qdot @ (controller.joint_damping * qdot))
    supply = float(qdot @ tau_ext)
    dVdt = potential + kinetic
    V_scale = abs(float(controller.potential_energy(q))) * float(np.linalg.norm(qdot))
    scale = (abs(Mqdd) + abs(half_Mdot) + sum(abs(t) for t in pot_terms) + abs(supply) + diss
             + float(np.abs(qdot) @ np.abs(tau)) + 1e-300)
    limits = getattr(controller, "torque_limits", None)
    saturated = bool(limits is not None and np.any((tau <= limits[0]) | (tau >= limits[1])))
    return {
        "dVdt": dVdt, "supply": supply, "dissipation": diss, "predicted": supply - diss, "scale": scale,
        "fd_noise": 1e-12 * V_scale / 1e-4 + 1e-10 * scale, "kinetic": kinetic, "potential": potential,
        "potential_fd": fd, "method": method, "saturated": saturated, "tau": tau,
    }


# ============================================================================ checks
def check_pointwise_passivity(controller, seed: int = 0, examples: int = 40, batch: int = 6) -> ControllerCheckResult:
    """dV/dt <= qdot^T tau_ext at random states (see the module docstring)."""
    t0 = time.perf_counter()
    name = "pointwise_passivity"
    meaning = "min over samples of (qdot^T tau_ext - dV/dt) / scale + tol (dimensionless)"
    robot = _robot(controller)
    worst = {"margin": math.inf, "ce": None}
    worst_identity = [0.0]
    worst_fd = [0.0]
    stats = {"samples": 0, "saturated_samples": 0, "saturated_violations": 0, "violations": 0, "method": None}

    def evaluate(q, qdot, tau_ext):
        b = power_balance(controller, q, qdot, tau_ext)
        stats["samples"] += 1
        stats["method"] = b["method"]
        tol = TOLERANCES["power"] if b["method"] == "analytic" else TOLERANCES["power_fd"]
        slack = tol * b["scale"] + (b["fd_noise"] if b["method"] != "analytic" else 0.0)
        margin = (b["supply"] - b["dVdt"] + slack) / b["scale"]
        identity = abs(b["dVdt"] - b["predicted"]) / b["scale"]
        worst_identity[0] = max(worst_identity[0], identity)
        worst_fd[0] = max(worst_fd[0], abs(b["potential"] - b["potential_fd"]) / (b["scale"] + b["fd_noise"] * 1e10))
        if b["saturated"]:
            stats["saturated_samples"] += 1
            if margin < 0:
                stats["saturated_violations"] += 1
        elif margin < 0:
            stats["violations"] += 1
        if margin < worst["margin"] and not b["saturated"]:
            worst["margin"] = margin
            worst["ce"] = {"q": q, "qdot": qdot, "tau_ext": tau_ext, "dVdt_W": b["dVdt"], "supply_W": b["supply"],
                           "predicted_W": b["predicted"], "dissipation_W": b["dissipation"]}
        return margin

    @_settings(examples)
    @hypothesis.seed(int(seed))
    @given(st.integers(0, 2**32 - 1), st.floats(-4.0, 0.5), st.floats(-3.0, 1.0), st.booleans())
    def search(s, log_v, log_t, zero_ext):
        rng = np.random.default_rng(s)
        m = math.inf
        for _ in range(batch):
            q = _random_q(rng, robot)
            dirv = rng.standard_normal(robot.nq)
            qdot = 10.0**log_v * dirv / np.linalg.norm(dirv)
            tau_ext = np.zeros(robot.nq) if zero_ext else 10.0**log_t * rng.standard_normal(robot.nq)
            m = min(m, evaluate(q, qdot, tau_ext))
        hypothesis.target(float(np.clip(-m, -1e12, 1e12)), label="violation")

    try:
        # deterministic probes: rest, and pure self-motion / gravity directions
        rng = np.random.default_rng(seed)
        for _ in range(4):
            q = _random_q(rng, robot)
            evaluate(q, np.zeros(robot.nq), np.zeros(robot.nq))
            g = robot.gravity(q)
            if np.linalg.norm(g) > 0:
                for sign in (1.0, -1.0):  # along and against gravity
                    evaluate(q, sign * 1e-3 * g / np.linalg.norm(g), np.zeros(robot.nq))
        search()
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    margin = worst["margin"] if math.isfinite(worst["margin"]) else 0.0
    passed = margin >= 0
    msg = ("OK: dV/dt <= qdot^T tau_ext at {} samples".format(stats["samples"]) if passed else
           "FAILED: dV/dt exceeds the supplied power qdot^T tau_ext ({} of {} samples): the closed loop is "
           "not passive with storage V".format(stats["violations"], stats["samples"]))
    return _result(name, passed, margin, meaning, msg, t0, None if passed else worst["ce"],
                   worst_identity_deviation=worst_identity[0], potential_rate_fd_deviation=worst_fd[0],
                   tolerance=TOLERANCES["power"], **stats, worst_counterexample=worst["ce"])


def check_skew_symmetry(robot, seed: int = 0, samples: int = 30) -> ControllerCheckResult:
    """Mdot - 2C skew-symmetric and Mdot = C + C^T, Mdot from central differences of crba."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    worst, ce = math.inf, None
    worst_fd = 0.0
    h = 1e-4
    for _ in range(samples):
        q = _random_q(rng, robot)
        v = rng.standard_normal(robot.nq) * 10.0 ** rng.uniform(-2, 0.5)
        n = float(np.linalg.norm(v))
        u = v / n
        Ms = [robot.mass_matrix(q + s * h * u) for s in (-2, -1, 1, 2)]
        Mdot_fd = n * (Ms[0] - 8 * Ms[1] + 8 * Ms[2] - Ms[3]) / (12 * h)
        C = robot.coriolis_matrix(q, v)
        N = Mdot_fd - 2 * C
        scale = float(np.linalg.norm(robot.mass_matrix(q), 2)) * n
        err_skew = float(np.abs(N + N.T).max()) / scale
        err_fd = float(np.abs(Mdot_fd - (C + C.T)).max()) / scale
        worst_fd = max(worst_fd, err_fd)
        m = TOLERANCES["skew"] - max(err_skew, err_fd)
        if m < worst:
            worst, ce = m, {"q": q, "qdot": v, "skew_defect": err_skew, "mdot_defect": err_fd}
    passed = worst >= 0
    return _result("skew_symmetry", passed, worst / TOLERANCES["skew"],
                   "1 - max(|N + N^T|, |Mdot_fd - C - C^T|) / (tol |M| |qdot|), N = Mdot - 2C",
                   "OK: Mdot - 2C is skew-symmetric (Mdot by central differences of crba)" if passed else
                   "FAILED: Mdot - 2C is not skew-symmetric: the Coriolis matrix does not match the mass matrix",
                   t0, None if passed else ce, samples=samples, worst_mdot_deviation=worst_fd, tolerance=TOLERANCES["skew"])


def _axis_angle(n: np.ndarray, theta: float) -> np.ndarray:
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K


def check_rotation_continuity(controller, seed: int = 0, samples: int = 12, delta: float = 1e-4) -> ControllerCheckResult:
    """Torque jump across theta = pi (see the module docstring)."""
    t0 = time.perf_counter()
    name = "rotation_continuity"
    meaning = "min over samples of 1 - |tau(pi - delta) - tau(pi + delta)| / (L k_rot ||J_w|| 2 delta)"
    robot = _robot(controller)
    rng = np.random.default_rng(seed)
    k = float(controller.rot_stiffness)
    worst, ce = math.inf, None
    try:
        for i in range(samples):
            q = _random_q(rng, robot, 0.1)
            p, R = robot.forward_kinematics(q)
            n = rng.standard_normal(3)
            n /= np.linalg.norm(n)
            Jw = robot.jacobian(q)[3:]
            taus = []
            for theta in (math.pi - delta, math.pi + delta):
                E = _axis_angle(n, theta)  # desired R R*^T
                c = _probe_copy(controller, p, E.T @ R, strip=True)
                taus.append(np.asarray(c.torque(q, np.zeros(robot.nq)), dtype=np.float64))
            jump = float(np.linalg.norm(taus[0] - taus[1]))
            allowed = TOLERANCES["rotation_lipschitz"] * k * float(np.linalg.norm(Jw, 2)) * 2 * delta
            m = 1.0 - jump / allowed
            if m < worst:
                worst, ce = m, {"q": q, "axis": n, "delta_rad": delta, "torque_jump_Nm": jump, "allowed_Nm": allowed,
                                "jump_over_k_rot": jump / k}
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    passed = worst >= 0
    return _result(name, passed, worst, meaning,
                   "OK: the rotational torque is continuous across theta = pi" if passed else
                   "FAILED: the rotational torque jumps by {:.3g} N m across theta = pi (a sign-flip / hemisphere "
                   "discontinuity)".format(ce["torque_jump_Nm"]), t0, None if passed else ce,
                   samples=samples, delta_rad=delta, worst=ce)


def check_gravity_compensation(controller, seed: int = 0, samples: int = 10) -> ControllerCheckResult:
    """tau(q, 0) == g(q) with the goal at the tool (optional terms removed), and the fact."""
    t0 = time.perf_counter()
    name = "gravity_compensation"
    meaning = "min over samples of 1 - |tau(q, 0) - g(q)| / (tol (|g(q)| + 1 N m))"
    robot = _robot(controller)
    rng = np.random.default_rng(seed)
    fact = bool(controller.passivity_facts().get("gravity_compensation", False))
    worst, ce = math.inf, None
    try:
        for _ in range(samples):
            q = _random_q(rng, robot)
            p, R = robot.forward_kinematics(q)
            c = _probe_copy(controller, p, R, strip=True)
            tau = np.asarray(c.torque(q, np.zeros(robot.nq)), dtype=np.float64)
            g = robot.gravity(q)
            err = float(np.linalg.norm(tau - g))
            m = 1.0 - err / (TOLERANCES["gravity"] * (float(np.linalg.norm(g)) + 1.0))
            if m < worst:
                worst, ce = m, {"q": q, "tau_at_rest_Nm": tau, "gravity_Nm": g, "error_Nm": err}
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    passed = fact and worst >= 0
    if passed:
        msg = "OK: tau(q, 0) at the goal equals the Pinocchio gravity torque"
    elif not fact:
        msg = "FAILED: gravity compensation is off (the arm sags; passivity of V needs g(q) cancelled)"
    else:
        msg = "FAILED: the torque at rest differs from g(q) by {:.3g} N m".format(ce["error_Nm"])
    return _result(name, passed, worst if fact else min(worst, -1.0), meaning, msg, t0, None if passed else ce,
                   structural=fact, worst=ce)


def check_joint_damping(controller, seed: int = 0, samples: int = 10) -> ControllerCheckResult:
    """D_q > 0 and strictly positive dissipation of self-motion (qdot in null(J))."""
    t0 = time.perf_counter()
    name = "joint_damping"
    meaning = "min over null-space samples of -qdot^T (tau(q, qdot) - tau(q, 0)) / |qdot|^2 - 1e-9 (N m s/rad)"
    robot = _robot(controller)
    rng = np.random.default_rng(seed)
    Dq = np.asarray(controller.joint_damping, dtype=np.float64)
    fact = bool(np.all(Dq > 0))
    worst, ce = math.inf, None
    try:
        for _ in range(samples):
            q = _random_q(rng, robot)
            J = robot.jacobian(q)
            _, _, Vt = np.linalg.svd(J)
            null = Vt[-1]
            qdot = 0.1 * null
            tau_v = np.asarray(controller.torque(q, qdot), dtype=np.float64)
            tau_0 = np.asarray(controller.torque(q, np.zeros(robot.nq)), dtype=np.float64)
            power = -float(qdot @ (tau_v - tau_0))
            b = power / float(qdot @ qdot)
            m = b - TOLERANCES["null_damping"]
            if m < worst:
                worst, ce = m, {"q": q, "qdot_null": qdot, "dissipated_power_W": power, "damping_Nms_per_rad": b}
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    passed = fact and worst >= 0
    reasons = []
    if not fact:
        reasons.append(f"D_q has entries <= 0 ({Dq.tolist()} N m s/rad)")
    if worst < 0:
        reasons.append("null-space self-motion is not dissipated (effective damping {:.3g} N m s/rad)".format(
            ce["damping_Nms_per_rad"]))
    msg = "OK: D_q > 0 and self-motion is dissipated" if passed else "FAILED: " + "; ".join(reasons)
    return _result(name, passed, worst if fact else min(worst, -TOLERANCES["null_damping"]), meaning, msg, t0,
                   None if passed else ce, structural=fact, joint_damping=Dq,
                   robot_joint_damping=np.asarray(robot.damping), worst=ce)


def check_optional_terms(controller) -> ControllerCheckResult:
    """Each configured optional term reported as keeping or breaking passivity."""
    t0 = time.perf_counter()
    facts = controller.passivity_facts()
    terms = {}
    broken = []
    post = facts.get("posture")
    if post is None:
        terms["posture"] = "not configured"
    elif post:
        terms["posture"] = "keeps passivity (joint-space potential, unprojected)"
    else:
        terms["posture"] = "BREAKS passivity (projected into the null space: not the gradient of a potential)"
        broken.append("posture (projected)")
    lim = facts.get("joint_limits")
    terms["joint_limits"] = "not configured" if lim is None else ("keeps passivity (potential)" if lim else "BREAKS passivity")
    if lim is False:
        broken.append("joint_limits")
    tl = facts.get("torque_limits")
    terms["torque_limits"] = "not configured" if tl is None else f"keeps passivity {tl} (see torque_saturation)"
    passed = not broken
    return _result("optional_terms", passed, 0.0 if passed else -1.0,
                   "0 when every configured term keeps the passivity inequality, -1 otherwise",
                   "OK: every configured term keeps passivity" if passed else
                   "FAILED: " + ", ".join(broken) + " breaks the passivity inequality", t0, None, terms=terms, facts=facts)


# ---------------------------------------------------------------------------- closed loop
def _goal_configuration(controller) -> np.ndarray:
    robot = _robot(controller)
    p, R = robot.forward_kinematics(robot.q_home)
    if np.linalg.norm(p - controller.goal_position) < 1e-9 and np.abs(R - controller.goal_rotation).max() < 1e-9:
        return robot.q_home.copy()
    return robot.ik(controller.goal_position, controller.goal_rotation, q0=robot.q_home)


def _start_state(controller, rng: np.random.Generator, q_goal: np.ndarray, max_offset=0.1, max_angle=0.3,
                 tries: int = 6) -> tuple[np.ndarray, dict]:
    robot = _robot(controller)
    for i in range(tries):
        scale = 0.7**i
        d = rng.standard_normal(3)
        off = d / np.linalg.norm(d) * rng.uniform(0.3, 1.0) * max_offset * scale
        n = rng.standard_normal(3)
        ang = rng.uniform(0.0, max_angle) * scale
        R = _axis_angle(n / np.linalg.norm(n), ang) @ controller.goal_rotation
        try:
            q = robot.ik(controller.goal_position + off, R, q0=q_goal, restarts=2, seed=int(rng.integers(1 << 30)))
        except InvalidInputError:
            continue
        return q, {"offset_m": off, "angle_rad": ang}
    return q_goal.copy(), {"offset_m": [0.0, 0.0, 0.0], "angle_rad": 0.0}


def check_closed_loop_ledger(controller, rate: float = 1000.0, seed: int = 0, runs: int = 4, duration: float = 1.0,
                             environments=None) -> ControllerCheckResult:
    """Energy ledger in MuJoCo with random passive environments and payloads."""
    t0 = time.perf_counter()
    name = "closed_loop_ledger"
    meaning = "min over runs and t of H(0) + err(t) - H(t) (J; 0 when H never exceeds H(0))"
    robot = _robot(controller)
    rng = np.random.default_rng(seed)
    per_run = []
    worst, ce = math.inf, None
    sat_break = 0
    try:
        q_goal = _goal_configuration(controller)
        tool_center = tool_geometry_center(robot, q_goal)
        for i in range(runs):
            q0, start = _start_state(controller, rng, q_goal)
            if environments is not None:
                env = environments[i % len(environments)]
            else:
                env = random_environment(robot, rng, center=controller.goal_position, q0=q0,
                                         obstacle_center=tool_center, kinds=("spring", "wall", "obstacle"),
                                         max_elements=2)
            tr = simulate(controller, q0, duration=duration, rate=rate, environment=env)
            s = tr.summary()
            s["start"] = start
            s["environment"] = tr.environment
            per_run.append(s)
            if tr.saturation_events and tr.worst_margin < 0:
                sat_break += 1
            if tr.worst_margin < worst:
                worst, ce = tr.worst_margin, {"q0": q0, "environment": tr.environment, "margin_J": tr.worst_margin,
                                        "energy_gain_J": tr.energy_gain, "error_estimate_J": tr.error_estimate}
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    passed = worst >= 0
    gain = max((r["energy_gain_J"] for r in per_run), default=0.0)
    err = max((r["error_estimate_J"] for r in per_run), default=0.0)
    msg = ("OK: H(t) <= H(0) + err(t) in {} runs with random passive environments (largest energy gain {:.3g} J, "
           "largest error estimate {:.3g} J)".format(runs, gain, err)
           if passed else "FAILED: the stored energy grew above its initial value by {:.3g} J (beyond the integrator's "
           "error estimate) in a passive environment".format(-worst))
    return _result(name, passed, worst, meaning, msg, t0, None if passed else ce, rate_hz=rate, runs=per_run,
                   largest_energy_gain_J=gain, largest_error_estimate_J=err, saturated_runs_breaking=sat_break)


def predicted_time_constant(controller, q=None) -> dict:
    """Slowest translational time constant of the closed loop predicted from the certified
    bounds (a diagnostic, not a condition of the stability proof).

    Along the slowest direction the tool behaves like m x'' + b x' + k x = 0 with
    k >= k_min (certified lambda_min(Hess V_d) = min S, N/m), b <= b_max (certified
    lambda_max(D) plus the joint damping reflected to the tool, N s/m) and m <= m_max
    (lambda_max of the translational Cartesian inertia (J_p M^-1 J_p^T)^-1 at q, kg).
    The slowest mode decays with tau = b / k when over-damped (b^2 >= 4 m k), else 2 m / b (s).
    """
    robot = _robot(controller)
    q = robot.q_home if q is None else q
    J = robot.jacobian(q)[:3]
    M = robot.mass_matrix(q)
    m_max = 1.0 / float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T)).min())
    Dj = np.asarray(controller.joint_damping, dtype=np.float64) + np.asarray(robot.damping, dtype=np.float64)
    b_joint = 1.0 / float(np.linalg.eigvalsh(J @ np.diag(1.0 / np.maximum(Dj, 1e-300)) @ J.T).min()) \
        if np.all(Dj > 0) else 0.0
    try:
        b = certified_bounds(controller.policy)
        k_min, d_max = b.stiffness_min, b.damping_max
    except Exception:  # noqa: BLE001 - not an ESPolicy: no certified bounds
        return {"time_constant_s": None, "reason": "no certified bounds (not an ESPolicy)"}
    b_max = d_max + b_joint
    if not (k_min > 0 and math.isfinite(b_max)):
        return {"time_constant_s": None, "reason": "certified bounds are not finite"}
    tau = b_max / k_min if b_max * b_max >= 4.0 * m_max * k_min else 2.0 * m_max / b_max
    return {"time_constant_s": float(tau), "stiffness_min_N_per_m": float(k_min), "damping_max_N_s_per_m": float(b_max),
            "inertia_max_kg": float(m_max), "overdamped": bool(b_max * b_max >= 4.0 * m_max * k_min)}


_FREE_MOTION_TOL = 1e-9


def check_free_motion(controller, rate: float = 1000.0, seed: int = 0, duration: float = 3.0,
                      position_tol: float = 0.01, orientation_tol: float = 0.05) -> ControllerCheckResult:
    """Free motion from an offset start, no environment.

    Pass/fail uses only what the stability proof implies for every correct controller,
    however soft: the storage V(q, qdot) never rises above V(0) (relative tolerance 1e-9)
    and has decreased by the end of the run. How close the tool gets (final errors against
    ``position_tol`` / ``orientation_tol``, the settling time) and the slowest time
    constant predicted from the certified bounds (:func:`predicted_time_constant`) are
    reported as diagnostics: convergence speed is not a condition of the proof.
    """
    t0 = time.perf_counter()
    name = "free_motion_convergence"
    meaning = ("min((V(0) (1 + 1e-9) - max_t V(t)) / V(0), (V(0) - V(T)) / V(0)), V the controller's storage "
               "(dimensionless; >= 0: the storage never rose and has decreased)")
    rng = np.random.default_rng(seed + 7919)
    try:
        q_goal = _goal_configuration(controller)
        q0, start = _start_state(controller, rng, q_goal)
        tr = simulate(controller, q0, duration=duration, rate=rate, error_estimate=None)
        pred = predicted_time_constant(controller, q_goal)
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    V = np.asarray(tr.storage, dtype=np.float64)
    V0 = float(V[0])
    if V0 > 0:
        rise = (V0 * (1 + _FREE_MOTION_TOL) - float(V.max())) / V0
        drop = (V0 - float(V[-1])) / V0
        margin = min(rise, drop)
    else:  # started at rest at the goal: nothing can decrease, nothing may rise
        margin = -float(V.max())
    ep, eR = float(tr.position_error[-1]), float(tr.orientation_error[-1])
    ok = (tr.position_error <= position_tol) & (tr.orientation_error <= orientation_tol)
    settle = None
    if ok[-1]:
        bad = np.flatnonzero(~ok)
        settle = float(tr.times[bad[-1] + 1]) if bad.size else 0.0
    passed = margin >= 0
    tau = pred.get("time_constant_s")
    diag = ("after {:g} s the tool is {:.3g} mm / {:.3g} rad from the goal (started {:.3g} mm / {:.3g} rad){}; "
            "predicted slowest time constant {}".format(
                duration, ep * 1e3, eR, float(tr.position_error[0]) * 1e3, float(tr.orientation_error[0]),
                "" if settle is None else f", within {position_tol * 1e3:g} mm / {orientation_tol:g} rad from {settle:.3g} s",
                "n/a" if tau is None else f"{tau:.3g} s"))
    if passed:
        msg = "OK: the storage decreased from {:.3g} J to {:.3g} J and never rose; {}".format(V0, float(V[-1]), diag)
    else:
        msg = "FAILED: the storage rose from {:.3g} J to {:.3g} J (max {:.3g} J) in free motion; {}".format(
            V0, float(V[-1]), float(V.max()), diag)
    return _result(name, passed, margin, meaning, msg, t0,
                   None if passed else {"q0": q0, "storage_start_J": V0, "storage_max_J": float(V.max()),
                                        "storage_end_J": float(V[-1])},
                   diagnostic=True, start=start, initial_position_error_m=float(tr.position_error[0]),
                   initial_orientation_error_rad=float(tr.orientation_error[0]), final_position_error_m=ep,
                   final_orientation_error_rad=eR, settling_time_s=settle, position_tol_m=position_tol,
                   orientation_tol_rad=orientation_tol, duration_s=duration, rate_hz=rate,
                   storage_start_J=V0, storage_end_J=float(V[-1]), storage_max_J=float(V.max()),
                   predicted=pred, energy_gain_J=tr.energy_gain)


# ---------------------------------------------------------------------------- discrete time
@dataclass
class RateScan:
    """Sample rates tried (Hz), their ledger margins (J), the highest rate found breaking."""

    rates: list
    margins: list
    holds: list
    notes: list
    breaking_rate: float | None
    lowest_holding_rate: float | None
    estimates: dict
    min_rate: float = 0.0

    def to_dict(self) -> dict:
        return _plain({"rates_hz": self.rates, "margins_J": self.margins, "holds": self.holds, "notes": self.notes,
                       "min_rate_hz": self.min_rate,
                       "breaking_rate_hz": self.breaking_rate, "lowest_holding_rate_hz": self.lowest_holding_rate,
                       "estimates": self.estimates})


def critical_rate_estimates(controller, q=None) -> dict:
    """Sample rates below which a sampled spring is expected to lose passivity / stability.

    k: translational stiffness, certified (lambda_max of Hess V_d over all x) and sampled;
    m_min = lambda_min of the translational Cartesian inertia (J_p M^-1 J_p^T)^-1 at q;
    b_min = the certified lower bound of D plus the joint damping (controller D_q and the
    robot's D_joint) reflected to the tool, 1 / lambda_max(J_p (D_q + D_joint)^-1 J_p^T).
    Nyquist: f = sqrt(k / m_min) / pi (two samples per period of the fastest mode);
    Colgate-Schenkel: a ZOH spring k with damping b is passive if b > k T / 2, f = k / (2 b).
    """
    robot = _robot(controller)
    q = robot.q_home if q is None else q
    J = robot.jacobian(q)[:3]
    M = robot.mass_matrix(q)
    m_min = 1.0 / float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T)).max())
    Dj = np.asarray(controller.joint_damping) + np.asarray(robot.damping)
    b_joint = 1.0 / float(np.linalg.eigvalsh(J @ np.diag(1.0 / np.maximum(Dj, 1e-300)) @ J.T).max()) if np.all(Dj > 0) else 0.0
    pol = controller.policy
    try:
        b = certified_bounds(pol)
        k_cert, d_min = b.stiffness_max, b.damping_min
    except Exception:  # noqa: BLE001 - not an ESPolicy: no certified bounds
        k_cert, d_min = math.inf, 0.0
    k_samp = float(sampled_extremes(pol, n=1024, seed=0)["stiffness_max"]) if hasattr(pol, "potential_hessian") else k_cert
    b_min = d_min + b_joint

    def est(k):
        return (math.sqrt(k / m_min) / math.pi if math.isfinite(k) else _BIG,
                k / (2 * b_min) if b_min > 0 and math.isfinite(k) else _BIG)

    nc, cc = est(k_cert)
    ns, cs = est(k_samp)
    return {"stiffness_certified_N_per_m": k_cert, "stiffness_sampled_N_per_m": k_samp, "m_min_kg": m_min,
            "damping_min_N_s_per_m": b_min, "policy_damping_min_N_s_per_m": d_min,
            "joint_damping_at_tool_N_s_per_m": b_joint, "nyquist_rate_certified_hz": nc,
            "colgate_rate_certified_hz": cc, "nyquist_rate_sampled_hz": ns, "colgate_rate_sampled_hz": cs}


_RUNAWAY_J = 1.0  # J: a stress run whose energy grows by this much has clearly broken the ledger


def _stress_state(controller, rng, q_goal, speed=0.2):
    robot = _robot(controller)
    J = robot.jacobian(q_goal)
    d = rng.standard_normal(3)
    v6 = np.concatenate([speed * d / np.linalg.norm(d), np.zeros(3)])
    return q_goal, np.linalg.pinv(J) @ v6


def _ledger_at_rate(controller, q0, qdot0, rate, duration):
    try:
        tr = simulate(controller, q0, qdot0, duration=duration, rate=rate, stop_on_energy_gain=_RUNAWAY_J)
    except ESImpedanceError as exc:
        return -_BIG, f"diverged: {type(exc).__name__}", None
    note = "stopped early" if tr.stopped_early else ""
    return tr.worst_margin, note, tr


def scan_sample_rates(controller, rate: float = 1000.0, seed: int = 0, min_rate: float = 20.0, duration: float = 1.0,
                      factor: float = math.sqrt(2.0), bisections: int = 3) -> RateScan:
    """Scan sample rates rate, rate / factor, ... >= min_rate; bisect (log scale) between the
    lowest holding and the highest breaking rate. Ledger margin as in simulate()."""
    rate = positive_float(rate, "rate", unit="Hz")
    min_rate = positive_float(min_rate, "min_rate", unit="Hz")
    duration = positive_float(duration, "duration", unit="s")
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 1.0):
        raise InvalidInputError(f"factor: expected a finite number > 1, got {factor!r}")
    if isinstance(bisections, bool) or not isinstance(bisections, (int, np.integer)) or bisections < 0:
        raise InvalidInputError(f"bisections: expected an integer >= 0, got {bisections!r}")
    rng = np.random.default_rng(seed + 104729)
    q_goal = _goal_configuration(controller)
    q0, qdot0 = _stress_state(controller, rng, q_goal)
    rates, margins, holds, notes = [], [], [], []

    def run(r):
        m, note, tr = _ledger_at_rate(controller, q0, qdot0, r, duration)
        rates.append(float(r)); margins.append(float(m)); holds.append(bool(m >= 0)); notes.append(note)
        return m >= 0

    r = float(rate)
    hold_r, break_r = None, None
    while r >= min_rate * (1 - 1e-9):
        if run(r):
            hold_r = r
            r /= factor
        else:
            break_r = r
            break
    if break_r is not None and hold_r is not None:
        for _ in range(bisections):
            mid = math.sqrt(hold_r * break_r)
            if run(mid):
                hold_r = mid
            else:
                break_r = mid
    return RateScan(rates, margins, holds, notes, break_r, hold_r, critical_rate_estimates(controller, q_goal), min_rate)


def check_discrete_time(controller, rate: float = 1000.0, seed: int = 0, duration: float = 1.0, scan: bool = True,
                        min_rate: float = 20.0) -> ControllerCheckResult:
    """Ledger at ``rate`` in a sampling-stress run, plus the breaking-rate scan."""
    t0 = time.perf_counter()
    name = "discrete_time"
    meaning = "ledger margin min_t H(0) + err(t) - H(t) (J) at the given rate, stress run"
    try:
        if scan:
            sc = scan_sample_rates(controller, rate, seed, min_rate=min_rate, duration=duration)
            margin = sc.margins[0]
            scan_d = sc.to_dict()
        else:
            rng = np.random.default_rng(seed + 104729)
            q0, qdot0 = _stress_state(controller, rng, _goal_configuration(controller))
            margin, _, _ = _ledger_at_rate(controller, q0, qdot0, rate, duration)
            scan_d = None
    except ESImpedanceError as exc:
        return _error_result(name, exc, t0, meaning)
    passed = margin >= 0
    if passed:
        msg = "OK: the ledger holds at {:g} Hz".format(rate)
        if scan_d is not None:
            br = scan_d["breaking_rate_hz"]
            msg += "; it breaks at {}".format("no rate >= {:g} Hz".format(min_rate) if br is None else f"{br:.4g} Hz")
    else:
        msg = "FAILED: the energy ledger breaks at the sample rate {:g} Hz (margin {:.3g} J)".format(rate, margin)
    det = {"rate_hz": rate, "timestep_s": default_timestep(rate), "duration_s": duration}
    if scan_d is not None:
        det["scan"] = scan_d
    return _result(name, passed, margin, meaning, msg, t0, None if passed else {"rate_hz": rate}, **det)


def _check_torque_saturation(controller, pointwise: ControllerCheckResult | None,
                             ledger: ControllerCheckResult | None) -> ControllerCheckResult:
    t0 = time.perf_counter()
    limits = getattr(controller, "torque_limits", None)
    sat_viol = int(pointwise.details.get("saturated_violations", 0)) if pointwise else 0
    sat_samples = int(pointwise.details.get("saturated_samples", 0)) if pointwise else 0
    runs = ledger.details.get("runs", []) if ledger else []
    events = sum(int(r.get("saturation_events", 0)) for r in runs)
    exceed = sum(int(r.get("actuator_limit_exceedances", 0)) for r in runs)
    broke = int(ledger.details.get("saturated_runs_breaking", 0)) if ledger else 0
    passed = sat_viol == 0 and broke == 0
    msg = ("OK: " + ("no torque limits configured" if limits is None else
                     f"{events} saturated control samples in closed loop, none broke the ledger")
           if passed else "FAILED: torque saturation broke passivity ({} pointwise violations at saturated states, "
           "{} closed-loop runs)".format(sat_viol, broke))
    if exceed:
        msg += f"; {exceed} control samples exceeded the robot's actuator range (would clip on the arm)"
    return _result("torque_saturation", passed, 0.0 if passed else -1.0,
                   "0 when saturation never broke passivity, -1 otherwise", msg, t0, None,
                   torque_limits_configured=limits is not None, closed_loop_saturation_events=events,
                   actuator_range_exceedances=exceed, pointwise_saturated_samples=sat_samples,
                   pointwise_saturated_violations=sat_viol, saturated_runs_breaking=broke)


# ============================================================================ registry
def _stock(controller) -> bool:
    """The library's own law (not a subclass that may change the torque)."""
    return type(controller) is CartesianESController


def _evidence(res: CheckResult, proof: bool) -> CheckResult:
    res.evidence = "proof" if (proof and res.passed) else "search"
    return res


@register("controller", "pointwise_passivity", budget_key="controller_examples", tolerance=TOLERANCES["power"],
          margin_meaning="min over samples of (qdot^T tau_ext - dV/dt) / scale + tol (dimensionless)", order=10)
def _run_pointwise(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    res = check_pointwise_passivity(c, ctx.seed_for("pointwise_passivity"), ctx.budget.controller_examples)
    f = c.passivity_facts()
    from .certificate import is_stock_policy

    proof = (_stock(c) and is_stock_policy(c.policy) and bool(f.get("gravity_compensation"))
             and f.get("posture") is not False and f.get("joint_limits") is not False and c.torque_limits is None)
    return _evidence(res, proof)


@register("controller", "skew_symmetry", tolerance=TOLERANCES["skew"],
          margin_meaning="1 - max(|N + N^T|, |Mdot_fd - C - C^T|) / (tol |M| |qdot|), N = Mdot - 2C", order=20)
def _run_skew(ctx: ControllerContext) -> CheckResult:
    return check_skew_symmetry(ctx.controller.robot, ctx.seed_for("skew_symmetry"))


@register("controller", "rotation_continuity", tolerance=TOLERANCES["rotation_lipschitz"],
          margin_meaning="1 - |tau(pi - delta) - tau(pi + delta)| / (L k_rot ||J_w|| 2 delta)", order=30)
def _run_rotation(ctx: ControllerContext) -> CheckResult:
    return _evidence(check_rotation_continuity(ctx.controller, ctx.seed_for("rotation_continuity")),
                     _stock(ctx.controller))


@register("controller", "gravity_compensation", tolerance=TOLERANCES["gravity"],
          margin_meaning="1 - |tau(q, 0) - g(q)| / (tol (|g(q)| + 1 N m))", order=40)
def _run_gravity(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    return _evidence(check_gravity_compensation(c, ctx.seed_for("gravity_compensation")),
                     _stock(c) and bool(c.passivity_facts().get("gravity_compensation")))


@register("controller", "joint_damping", tolerance=TOLERANCES["null_damping"],
          margin_meaning="min null-space -qdot^T (tau(q, qdot) - tau(q, 0)) / |qdot|^2 - 1e-9 (N m s/rad)", order=50)
def _run_joint_damping(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    return _evidence(check_joint_damping(c, ctx.seed_for("joint_damping")),
                     _stock(c) and bool(np.all(np.asarray(c.joint_damping) > 0)))


@register("controller", "optional_terms", margin_meaning="0 when every configured term keeps passivity, -1 otherwise",
          order=60)
def _run_optional(ctx: ControllerContext) -> CheckResult:
    return _evidence(check_optional_terms(ctx.controller), _stock(ctx.controller))


@register("controller", "closed_loop_ledger", budget_key="runs",
          margin_meaning="min over runs and t of H(0) + err(t) - H(t) (J)", order=70)
def _run_ledger(ctx: ControllerContext) -> CheckResult:
    b = ctx.budget
    return check_closed_loop_ledger(ctx.controller, ctx.rate, ctx.seed_for("closed_loop_ledger"), b.runs, b.duration)


@register("controller", "free_motion_convergence", budget_key="convergence_duration", kind="diagnostic",
          margin_meaning="storage never rises and has decreased (dimensionless)", order=80)
def _run_free_motion(ctx: ControllerContext) -> CheckResult:
    return check_free_motion(ctx.controller, ctx.rate, ctx.seed_for("free_motion_convergence"),
                             ctx.budget.convergence_duration)


@register("controller", "discrete_time", budget_key="duration",
          margin_meaning="ledger margin at the given rate, stress run (J)", order=90)
def _run_discrete(ctx: ControllerContext) -> CheckResult:
    o = ctx.options
    return check_discrete_time(ctx.controller, ctx.rate, ctx.seed_for("discrete_time"), ctx.budget.duration,
                               o.get("scan", True), o.get("min_rate", 20.0))


@register("controller", "torque_saturation", margin_meaning="0 when saturation never broke passivity, -1 otherwise",
          order=100)
def _run_saturation(ctx: ControllerContext) -> CheckResult:
    return _check_torque_saturation(ctx.controller, ctx.results.get("pointwise_passivity"),
                                    ctx.results.get("closed_loop_ledger"))


#: checks whose results another check reads (run when that one is wanted)
DEPENDS = {"torque_saturation": ("pointwise_passivity", "closed_loop_ledger")}


def controller_check_names() -> tuple[str, ...]:
    return tuple(c.name for c in registered_checks("controller"))


# ============================================================================ entry point
def _as_controller(policy_or_controller, robot, controller_kwargs):
    if isinstance(policy_or_controller, CartesianESController):
        c = policy_or_controller
        if robot is not None and isinstance(robot, str) and robot != c.robot.name:
            raise InvalidInputError(
                f"robot: the controller runs on {c.robot.name!r}, got robot={robot!r}")
        return c, None
    from es_impedance.controller_spec import ControllerSpec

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
) -> ControllerCertificate:
    """Run the registered controller checks and return a :class:`ControllerCertificate`.

    Args:
        policy: an ESPolicy of dim 3 (built into a controller by ``spec`` or by
            ControllerSpec(robot, **controller_kwargs)) or a CartesianESController (used as is).
        robot: robot name or RobotSpec/RobotModel; default "yumi_right" for a policy and the
            controller's own robot for a controller (a different name given with a
            controller is an error).
        rate: controller sample rate (Hz) for the closed-loop checks (default: the spec's
            rate, else 1000; 250 for EGM).
        seed: every check's seed derives from it and the check's name.
        spec: an :class:`es_impedance.controller_spec.ControllerSpec` (what will run): the
            certificate records its dict.
        checks: subset of the registered controller check names (default all).
        budget: "quick", "default", "thorough" or a Budget (controller_examples, runs,
            duration, convergence_duration); ``examples``, ``runs``, ``duration``,
            ``convergence_duration`` override single fields.
        scan, min_rate: the sample-rate scan of discrete_time.
    """
    t0 = time.perf_counter()
    _, b = resolve_budget(budget)
    over = {k: v for k, v in (("controller_examples", examples), ("runs", runs), ("duration", duration),
                              ("convergence_duration", convergence_duration)) if v is not None}
    if "controller_examples" in over:
        over["controller_examples"] = _count(over["controller_examples"], "examples")
    if "runs" in over:
        over["runs"] = _count(over["runs"], "runs")
    for k in ("duration", "convergence_duration"):
        if k in over:
            over[k] = positive_float(over[k], k, unit="s")
    from dataclasses import replace as _replace

    b = _replace(b, **over)
    seed = _count(seed, "seed", 0)
    min_rate = positive_float(min_rate, "min_rate", unit="Hz")
    names = controller_check_names()
    wanted = names if checks is None else tuple(checks)
    unknown = [c for c in wanted if c not in names]
    if unknown:
        raise InvalidInputError(f"checks: unknown check names {unknown}; known: {', '.join(names)}")
    if spec is not None:
        from es_impedance.controller_spec import ControllerSpec

        if not isinstance(spec, ControllerSpec):
            raise InvalidInputError(f"spec: expected a ControllerSpec, got {type(spec).__name__}")
        if isinstance(policy, CartesianESController):
            raise InvalidInputError("spec: give the policy (the spec builds the controller), not a controller")
        controller = spec.build(policy)
    else:
        controller, spec = _as_controller(policy, robot, controller_kwargs)
    if rate is None:
        rate = spec.rate if spec is not None else 1000.0
    rate = positive_float(rate, "rate", unit="Hz")
    run_set = set(wanted)
    for w in wanted:
        run_set.update(DEPENDS.get(w, ()))
    ctx = ControllerContext(controller, rate, int(seed), b)
    ctx.options = {"scan": bool(scan), "min_rate": min_rate}
    for cs in registered_checks("controller"):
        if cs.name not in run_set:
            continue
        t1 = time.perf_counter()
        try:
            res = cs.function(ctx)
        except Exception as exc:  # noqa: BLE001 - a controller that raises is a finding, not a crash
            res = _error_result(cs.name, exc, t1, cs.margin_meaning)
        res.kind = cs.kind
        if not res.margin_meaning:
            res.margin_meaning = cs.margin_meaning
        ctx.results[cs.name] = res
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
    ok = all(c.passed for c in out.values() if c.kind == "condition")
    return ControllerCertificate(ok, controller.robot.name, rate, int(seed), out, bounds,
                                 _plain(controller.passivity_facts()), _plain(info), time.perf_counter() - t0,
                                 None if spec is None else spec.to_dict())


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
    raise AttributeError(f"module 'verify.controller' has no attribute {name!r}")
