"""The search core of the policy checks: the probe (validated, counted policy calls), the
tracker of worst margins, the seeded hypothesis search, tolerances and result assembly.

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

from . import strategies as vst
from .registry import check_seed
from .results import CheckResult, finite_float, plain

__all__ = ["EPS", "TOLERANCES", "PolicyEvaluationError", "CheckResult"]


EPS = float(np.finfo(np.float64).eps)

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


# ============================================================================ results
_plain = plain
_finite_float = finite_float


class PolicyEvaluationError(RuntimeError):
    """A policy method raised or returned a malformed/non-finite result during a check."""

    def __init__(self, message: str, state: dict | None = None):
        super().__init__(message)
        self.state = state


# ============================================================================ probe
class _Probe:
    """Calls the policy protocol, validates the outputs (shape, finite, float64), counts
    evaluations and pins down the offending state when a batch call fails."""

    def __init__(self, policy: Any):
        try:
            self.dim = int(policy.dim)
        except Exception as exc:  # noqa: BLE001 - any failure means no protocol
            raise PolicyEvaluationError(f"policy.dim: not available ({type(exc).__name__}: {exc})") from None
        if self.dim < 1:
            raise PolicyEvaluationError(f"policy.dim: expected a positive integer, got {policy.dim!r}")
        for name in ("potential", "potential_grad", "damping", "action"):
            if not callable(getattr(policy, name, None)):
                raise PolicyEvaluationError(f"policy.{name}: missing (the policy protocol needs it)")
        self.policy = policy
        self.has_hessian = callable(getattr(policy, "potential_hessian", None))
        self.evaluations = 0
        self._scales: tuple[float, float] | None = None

    @property
    def offset_norm(self) -> float:
        """|x*| (m) of the rounding scale (see :func:`_centering_scales`; computed on first use)."""
        return self._rounding_scales()[0]

    @property
    def energy_offset(self) -> float:
        """|Psi(x*)| (J) of the rounding scale (see :func:`_centering_scales`)."""
        return self._rounding_scales()[1]

    def _rounding_scales(self) -> tuple[float, float]:
        if self._scales is None:
            self._scales = (0.0, 0.0)  # while measuring, and when the measurement fails
            try:
                self._scales = _centering_scales(self.policy, self)
            except PolicyEvaluationError:
                pass  # the checks that evaluate the failing method report it themselves
        return self._scales

    def _call(self, method: str, args: tuple, shape: tuple) -> np.ndarray:
        fn = getattr(self.policy, method)
        n = int(np.prod(args[0].shape[:-1])) if args[0].ndim > 1 else 1
        self.evaluations += n
        try:
            out = np.asarray(fn(*args), dtype=np.float64)
        except Exception as exc:  # noqa: BLE001 - a policy error is a finding, not a crash
            raise PolicyEvaluationError(
                f"policy.{method} raised {type(exc).__name__}: {exc}", self._locate(method, args)
            ) from exc
        if out.shape != shape:
            raise PolicyEvaluationError(
                f"policy.{method}: expected output shape {shape}, got {out.shape}", _args_state(method, args, 0)
            )
        if not np.isfinite(out).all():
            idx = np.argwhere(~np.isfinite(out.reshape(n, -1)))[0][0] if n > 1 else 0
            raise PolicyEvaluationError(
                f"policy.{method}: returned a non-finite value", _args_state(method, args, int(idx))
            )
        return out

    def _locate(self, method: str, args: tuple) -> dict | None:
        if args[0].ndim < 2:
            return _args_state(method, args, None)
        fn = getattr(self.policy, method)
        for i in range(args[0].shape[0]):
            try:
                fn(*(a[i] for a in args))
            except Exception:  # noqa: BLE001
                return _args_state(method, args, i)
        return _args_state(method, args, 0)

    def V(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential", (x,), x.shape[:-1])

    def G(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential_grad", (x,), x.shape)

    def H(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential_hessian", (x,), x.shape + (self.dim,))

    def D(self, v: np.ndarray) -> np.ndarray:
        return self._call("damping", (v,), v.shape + (self.dim,))

    def U(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._call("action", (x, v), x.shape)

    def reference_force(self, length_scale: float, velocity_scale: float, seed: int = 0) -> float:
        """F_ref: the largest |grad V_d| at radius length_scale and |D(v) v| at speed
        velocity_scale over the coordinate axes and 8 random directions, N. Used as an
        absolute rounding floor relative to the policy's own force magnitude."""
        rng = np.random.default_rng(seed)
        dirs = np.concatenate([np.eye(self.dim), -np.eye(self.dim), vst._unit_rows(rng, 8, self.dim, 0.0)])
        g = self.G(dirs * length_scale)
        v = dirs * velocity_scale
        Dv = np.einsum("bij,bj->bi", self.D(v), v)
        return float(max(np.max(_norm(g)), np.max(_norm(Dv))))

    def force_scale(self, x: np.ndarray) -> np.ndarray:
        """|Psi(x*)| / (|x| + |x*|) (0 without an offset), N: the magnitude of the gradient
        terms that cancel in a re-centred potential's gradient."""
        if self.offset_norm == 0.0:
            return np.zeros(x.shape[:-1])
        return self.energy_offset / (np.linalg.norm(x, axis=-1) + self.offset_norm)

    def energy_scale(self, x: np.ndarray, V: np.ndarray, G: np.ndarray) -> np.ndarray:
        """E(x) = |V| + |grad V| (|x| + |x*|) + |Psi(x*)| (see module docstring), J."""
        return (
            np.abs(V)
            + np.linalg.norm(G, axis=-1) * (np.linalg.norm(x, axis=-1) + self.offset_norm)
            + self.energy_offset
        )


def _args_state(method: str, args: tuple, i: int | None) -> dict:
    names = ("v",) if method == "damping" else ("x", "v")
    if i is None:
        return {n: np.asarray(a).tolist() for n, a in zip(names, args)}
    return {n: np.asarray(a)[i].tolist() for n, a in zip(names, args)}


def _centering_scales(policy: Any, probe: "_Probe") -> tuple[float, float]:
    """(|x*|, |Psi(x*)|): the rounding scale of a re-centred potential V = Psi(x + x*) - Psi(x*).

    From the policy's canonical artefact when it has one (verify.artefact.trusted_centering),
    never from what the object declares about itself. For a black box it is *measured*
    (:func:`measured_rounding_offset`): a black box only widens the tolerances by being
    imprecise for real, and never beyond 100 times its own energy at unit distance."""
    from .artefact import TrustedView, artefact_of, trusted_centering

    if isinstance(policy, TrustedView):
        if policy.centering is not None or policy.canonical:
            return trusted_centering(policy)
    elif artefact_of(policy) is not None:
        return trusted_centering(policy)
    return measured_rounding_offset(probe)


def measured_rounding_offset(probe: "_Probe", samples: int = 48, length_scale: float = 1.0) -> tuple[float, float]:
    """(0, E0) for a black box: E0 = n / eps with n the largest rounding residual
    |V(x (1 + d)) - V(x) - d grad V(x).x| (d = 2^-26) at states 1e-9 .. 1e-5 length_scale from
    the goal, where the true residual is ~1e-30 of V: what is left is the rounding of the terms
    that cancel in V (|Psi(x*)| eps for a re-centred potential, ~0 otherwise). Capped at
    100 max |V| at unit distance."""
    rng = np.random.default_rng(0)
    e = vst._unit_rows(rng, samples, probe.dim, 0.0)
    r = length_scale * 10.0 ** rng.uniform(-9.0, -5.0, samples)
    x = e * r[:, None]
    d = 2.0 ** -26
    Vx = probe.V(x)
    Vy = probe.V(x * (1.0 + d))
    Gx = probe.G(x)
    resid = np.abs(Vy - Vx - d * np.sum(Gx * x, axis=-1))
    n = float(np.max(resid)) if resid.size else 0.0
    ref = float(np.max(np.abs(probe.V(e[:8] * length_scale))))
    e0 = min(n / EPS, 100.0 * ref)
    if not (math.isfinite(e0) and e0 > 0.0):
        return 0.0, 0.0
    return 0.0, e0  # no offset is known: E(x) gains E0 only (and the force scale stays 0)


# ============================================================================ search
class _Tracker:
    """Keeps the worst margin, its counterexample and per-criterion minima."""

    def __init__(self) -> None:
        self.margin = math.inf
        self.counterexample: dict | None = None
        self.criterion: str | None = None
        self.sub: dict[str, float] = {}
        self.examples = 0
        self.error: PolicyEvaluationError | None = None
        self.extra: dict[str, Any] = {}

    def offer(self, criterion: str, margins: np.ndarray, describe: Callable[[int], dict]) -> float:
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


def _settings(examples: int) -> settings:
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


def _search(strategy: st.SearchStrategy, body: Callable[[Any], float], examples: int, seed: int, tracker: _Tracker) -> None:
    """Run ``body`` on ``examples`` hypothesis examples of ``strategy`` (seeded), steering
    towards low margins with ``hypothesis.target``. A policy error stops the search."""
    if examples <= 0:
        return

    @_settings(examples)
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


def _guarded(tracker: _Tracker, fn: Callable[[], Any]) -> None:
    if tracker.error is not None:
        return
    try:
        fn()
    except PolicyEvaluationError as exc:
        tracker.error = exc


def _result(
    name: str,
    tracker: _Tracker,
    probe: _Probe | None,
    tolerance: float,
    meaning: str,
    t0: float,
    details: dict | None = None,
    evaluations: int | None = None,
) -> CheckResult:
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


class _CheckRun:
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
        self.tracker = _Tracker()
        self.probe: _Probe | None
        try:
            self.probe = _Probe(policy)
        except PolicyEvaluationError as exc:
            self.probe = None
            self.tracker.error = exc

    def result(self, details: dict | None = None) -> CheckResult:
        """The :class:`CheckResult` of this run so far (see :func:`_result`)."""
        return _result(self.name, self.tracker, self.probe, self.tolerance, self.meaning, self.t0, details)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den with 0/0 = 0 and x/0 = sign(x) inf."""
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = num / den
        out = np.where(den == 0.0, np.where(num == 0.0, 0.0, np.copysign(np.inf, num)), out)
    return out


def _row(a: np.ndarray, i: int) -> list:
    return np.asarray(a)[i].tolist()


def _norm(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a, axis=-1)


def _seed(seed: int, name: str) -> int:
    """Seed of the search ``name`` derived from the certificate seed (no hand-numbered salts)."""
    return check_seed(seed, name)


