"""The search core of the policy checks: the tracker of worst margins, the seeded
hypothesis search, tolerances and result assembly (the probe of the policy, validated and
counted calls, is :mod:`verify.probe`).

The checks themselves live in one module per family (verify.potential_checks,
verify.damping_checks, verify.passivity, verify.activation_check); verify.properties
re-exports them. What follows describes every behavioural check.

Behavioural checks of the properties the energy-shaping stability proof rests on.

Every check takes ANY object with the policy protocol::

    policy.dim                    int
    policy.potential(x)           (..., dim) -> (...)            V_d, J
    policy.potential_grad(x)      (..., dim) -> (..., dim)       grad V_d, N
    policy.damping(v)             (..., dim) -> (..., dim, dim)  D(v), N s/m
    policy.action(x, v)           (..., dim) -> (..., dim)       u, N
    policy.potential_hessian(x)   optional, (..., dim, dim), N/m

and only calls those methods (verify never changes a policy). Each check runs a seeded
hypothesis search (``@hypothesis.seed``, no database, generate and target phases; every
example evaluates a whole batch of states in one call; ``hypothesis.target`` steers
towards the worst normalised violation) plus a few deterministic probes (the zero state,
axis-aligned states at every decade), and returns a :class:`CheckResult`.

Margins. Every check reduces its sub-criteria to normalised, dimensionless margins
such that ``margin >= 0`` passes; the reported ``margin`` is the minimum over all
evaluated states and sub-criteria (its meaning is stated in ``margin_meaning``) and the
``counterexample`` is the state that attains it. Tolerances are relative to the
magnitudes of the terms involved (never absolute), so that correct policies whose weights
are scaled by 1e-3 .. 1e3 give no false alarms. The energy-noise scale of V_d at x is

    E(x) = |V_d(x)| + |grad V_d(x)| (|x| + |x*|) + |Psi(x*)|

(x*, Psi(x*): the offset and value of the canonical rebuild of a re-centred ESPolicy's
artefact, see verify.artefact; 0 for a black box: nothing it declares widens a tolerance), which bounds the magnitude of the terms that cancel in V_d(x).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
import hypothesis
from hypothesis import HealthCheck, Phase, Verbosity, given, settings
from hypothesis import strategies as st

from .probe import EPS, PolicyEvaluationError, Probe
from .results import CheckResult

__all__ = ["EPS", "TOLERANCES", "PolicyEvaluationError", "CheckResult", "Probe", "Tracker", "CheckRun",
           "search_settings", "run_search", "guarded", "check_result", "safe_ratio", "row_list", "row_norms"]

#: Relative tolerances (dimensionless) of the checks' sub-criteria.
TOLERANCES: dict[str, float] = {
    # convexity: allowed violation of midpoint / first-order inequalities relative to E
    "convexity": 1e-9,
    # convexity: lambda_min(Hess V_d) >= -tol * ||Hess V_d||_2
    "hessian_psd": 1e-9,
    # minimum_at_goal: |V_d(0)| <= tol * E_ref (E at radius length_scale)
    "goal_value": 1e-8,
    # minimum_at_goal: implied minimiser offset |grad V_d(0)| / curvature <= tol * length_scale
    "goal_offset": 1e-6,
    # minimum_at_goal: or |grad V_d(0)| <= tol * F_ref (the force at radius length_scale):
    # a flat potential's re-centring leaves a residual force at solver accuracy
    "goal_force": 1e-7,
    # minimum_at_goal / radial: V_d >= -tol * E
    "positivity": 1e-9,
    # damping: lambda_min(D) / lambda_max(D) >= this times dim: definite beyond the rounding
    # of D's own scale (forming D and the symmetric eigensolver err by a few dim eps
    # lambda_max(D)); a D = L L^T + d_min I with d_min = 1e-12 is no false alarm
    "damping_ratio": 8.0 * EPS,
    # damping: ||D - D^T||_F <= tol ||D||_F
    "damping_symmetry": 1e-12,
    # action: |u + grad V_d + D v| <= tol (|u| + |grad V_d| + |D v| + F + 1e-3 F_ref),
    # F = |Psi(x*)|/(|x|+|x*|), F_ref = the policy's force at radius length_scale
    "action": 1e-7,
    # gradient vs central differences of V_d: relative to |grad V_d| (+ rounding)
    "finite_difference": 1e-5,
    # radial: cos(angle(grad V_d, x)) at large radius must exceed this
    "radial_slope": 1e-12,
    # radial: d log(V_d - V_d(0)) / d log r at the largest radius >= this
    "radial_growth": 0.5,
    # passivity pointwise identity: |dV/dt - (v.f - v.D v)| <= tol * sum of |terms|
    "power_identity": 1e-8,
    # passivity pointwise inequality: dV/dt - v.f <= tol * sum of |terms| and
    # v.D(v).v >= -tol |v| |D(v) v| (the dissipation is not negative beyond rounding)
    "power_inequality": 1e-8,
    # passivity ledger: R <= safety * (accumulated step-doubling error estimate)
    #                        + tol * (sum of |energy terms|)
    # (tol covers a step whose error estimate was coincidentally small: ~1e3 local steps'
    # worth; the pointwise identity above is the precise test, the ledger the integral one)
    "ledger": 1e-4,
    "ledger_safety": 2.0,
    # passivity ledger: accepted per-step error estimate <= this * energy scale
    "ledger_local": 1e-7,
}


# ============================================================================ search
class Tracker:
    """Keeps the worst margin, its counterexample and per-criterion minima of one check
    (margins are dimensionless, >= 0 passes); ``error`` holds a policy error that stopped it."""

    def __init__(self) -> None:
        self.margin = math.inf
        self.counterexample: dict | None = None
        self.criterion: str | None = None
        self.sub: dict[str, float] = {}
        self.examples = 0
        self.error: PolicyEvaluationError | None = None
        self.extra: dict[str, Any] = {}

    def offer(self, criterion: str, margins: np.ndarray, describe: Callable[[int], dict]) -> float:
        """Record the margins of ``criterion`` (NaN counts as -inf); ``describe(i)`` gives the
        counterexample dict of the worst entry i when it is the worst so far. Returns the
        smallest margin offered (inf for none)."""
        m = np.asarray(margins, dtype=np.float64).ravel()
        if m.size == 0:
            return math.inf
        m = np.where(np.isnan(m), -np.inf, m)
        i = int(np.argmin(m))
        worst = float(m[i])
        self.sub[criterion] = min(self.sub.get(criterion, math.inf), worst)
        if worst < self.margin:
            self.margin = worst
            self.criterion = criterion
            ce = describe(i)
            ce["criterion"] = criterion
            self.counterexample = ce
        return worst


def search_settings(examples: int) -> settings:
    """The one hypothesis configuration of every verify search: ``examples`` examples, no
    database, no deadline, generate and target phases, quiet (seeded by the caller)."""
    return settings(
        max_examples=max(int(examples), 1),
        database=None,
        deadline=None,
        derandomize=False,
        phases=(Phase.generate, Phase.target),
        suppress_health_check=list(HealthCheck),
        verbosity=Verbosity.quiet,
        print_blob=False,
        report_multiple_bugs=False,
    )


def run_search(strategy: st.SearchStrategy, body: Callable[[Any], float], examples: int, seed: int, tracker: Tracker) -> None:
    """Run ``body`` on ``examples`` hypothesis examples of ``strategy`` (seeded), steering
    towards low margins with ``hypothesis.target``. A policy error stops the search."""
    if examples <= 0:
        return

    @search_settings(examples)
    @hypothesis.seed(int(seed))
    @given(strategy)
    def run(sample):
        if tracker.error is not None:
            return
        try:
            worst = body(sample)
        except PolicyEvaluationError as exc:
            tracker.error = exc
            return
        tracker.examples += 1
        hypothesis.target(float(np.clip(-worst, -1e12, 1e12)) if not math.isnan(worst) else 1e12, label="violation")

    run()


def guarded(tracker: Tracker, fn: Callable[[], Any]) -> None:
    """Run ``fn()`` unless the tracker already holds an error; a PolicyEvaluationError it
    raises is kept in ``tracker.error`` (the check then fails with it)."""
    if tracker.error is not None:
        return
    try:
        fn()
    except PolicyEvaluationError as exc:
        tracker.error = exc


def check_result(
    name: str,
    tracker: Tracker,
    probe: Probe | None,
    tolerance: float,
    meaning: str,
    t0: float,
    details: dict | None = None,
    evaluations: int | None = None,
) -> CheckResult:
    """The :class:`CheckResult` of check ``name`` from its tracker: passed when the worst
    margin is >= 0 and no policy error occurred (then margin -max float and the error's
    state as counterexample); evaluations from the probe unless given; seconds since t0."""
    details = dict(details or {})
    details["sub_margins"] = {k: v for k, v in tracker.sub.items()}
    details["worst_criterion"] = tracker.criterion
    details.update(tracker.extra)
    margin = tracker.margin
    counterexample = tracker.counterexample
    if tracker.error is not None:
        passed = False
        message = f"FAILED: the policy could not be evaluated: {tracker.error}"
        details["error"] = str(tracker.error)
        counterexample = tracker.error.state if tracker.error.state is not None else counterexample
        margin = -np.finfo(np.float64).max if not math.isfinite(margin) or margin >= 0 else margin
    elif not math.isfinite(margin) and margin > 0:
        passed, message = False, "FAILED: nothing was evaluated"
    else:
        passed = margin >= 0.0
        if passed:
            message = f"OK: worst margin {margin:.3e} ({tracker.criterion})"
        else:
            message = f"FAILED: {tracker.criterion} violated, margin {margin:.3e}"
    return CheckResult(
        name=name,
        passed=passed,
        margin=margin,
        tolerance=tolerance,
        margin_meaning=meaning,
        counterexample=counterexample,
        evaluations=evaluations if evaluations is not None else (probe.evaluations if probe is not None else 0),
        seconds=time.perf_counter() - t0,
        message=message,
        details=details,
        examples=tracker.examples,
    )


class CheckRun:
    """One run of a behavioural check: what its result reports (the check's name, the
    meaning of its margin, the tolerance, the start time) and, while it runs, the probe of
    the policy and the tracker of worst margins.

    ``probe`` is None when the policy does not follow the protocol; the tracker then holds
    that error, so :meth:`result` reports a failed check with no evaluations.
    """

    def __init__(self, policy: Any, name: str, meaning: str, tolerance: float) -> None:
        self.t0 = time.perf_counter()
        self.name = name
        self.meaning = meaning
        self.tolerance = tolerance
        self.tracker = Tracker()
        self.probe: Probe | None
        try:
            self.probe = Probe(policy)
        except PolicyEvaluationError as exc:
            self.probe = None
            self.tracker.error = exc

    def result(self, details: dict | None = None) -> CheckResult:
        """The :class:`CheckResult` of this run so far (see :func:`check_result`)."""
        return check_result(self.name, self.tracker, self.probe, self.tolerance, self.meaning, self.t0, details)


def safe_ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den with 0/0 = 0 and x/0 = sign(x) inf."""
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = num / den
        out = np.where(den == 0.0, np.where(num == 0.0, 0.0, np.copysign(np.inf, num)), out)
    return out


def row_list(a: np.ndarray, i: int) -> list:
    """Row i of ``a`` as a plain list (for counterexamples)."""
    return np.asarray(a)[i].tolist()


def row_norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norms over the last axis."""
    return np.linalg.norm(a, axis=-1)
