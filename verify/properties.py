"""Behavioural checks of the properties the energy-shaping stability proof rests on.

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

(x*, Psi(x*): a re-centred policy's offset and value, read from ``policy.centering`` when
it has one, else 0), which bounds the magnitude of the terms that cancel in V_d(x).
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

__all__ = [
    "CheckResult",
    "PolicyEvaluationError",
    "TOLERANCES",
    "CHECK_NAMES",
    "check_convexity",
    "check_minimum_at_goal",
    "check_damping_positive_definite",
    "check_action_structure",
    "check_radial_unboundedness",
    "check_passivity",
    "check_activation",
]

CHECK_NAMES = (
    "convexity",
    "minimum_at_goal",
    "damping_positive_definite",
    "action_structure",
    "radial_unboundedness",
    "passivity",
    "gradient_continuity",
)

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
    # minimum_at_goal / radial: V_d >= -tol * E
    "positivity": 1e-9,
    # damping: lambda_min(D) / lambda_max(D) >= this (numerically definite)
    "damping_ratio": 1e3 * EPS,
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
        self.offset_norm, self.energy_offset = _centering_scales(policy)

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


def _centering_scales(policy: Any) -> tuple[float, float]:
    """(|x*|, |Psi(x*)|) of a re-centred policy (duck-typed ``policy.centering``), else 0."""
    try:
        c = getattr(policy, "centering", None)
        off = float(np.linalg.norm(np.asarray(c.offset, dtype=np.float64))) if c is not None else 0.0
        val = abs(float(c.value)) if c is not None else 0.0
    except Exception:  # noqa: BLE001 - centring info is optional
        return 0.0, 0.0
    if not (math.isfinite(off) and math.isfinite(val)):
        return 0.0, 0.0
    return off, val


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


def _make_probe(policy: Any, name: str, meaning: str, tolerance: float, t0: float) -> tuple[_Probe | None, CheckResult | None]:
    try:
        return _Probe(policy), None
    except PolicyEvaluationError as exc:
        tr = _Tracker()
        tr.error = exc
        return None, _result(name, tr, None, tolerance, meaning, t0)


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


# ============================================================================ convexity
_CONVEXITY_MEANING = (
    "min over pairs (a, b) of the convexity slack / E + tol, for the midpoint "
    "((V(a)+V(b))/2 - V((a+b)/2)) and first-order (V(b) - V(a) - grad V(a).(b-a)) "
    "inequalities, E the energy-noise scale (J/J, dimensionless); and of "
    "lambda_min(Hess V_d)/||Hess V_d|| + tol where a Hessian exists"
)


def check_convexity(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 40,
    batch: int = 64,
    length_scale: float = 1.0,
) -> CheckResult:
    """Convexity of V_d: midpoint and first-order conditions on pairs of states (near
    pairs at separations down to 1e-8, far pairs up to 1e4 length_scale) and, where
    ``potential_hessian`` exists, its smallest eigenvalue."""
    t0 = time.perf_counter()
    tol, tol_h = TOLERANCES["convexity"], TOLERANCES["hessian_psd"]
    probe, bad = _make_probe(policy, "convexity", _CONVEXITY_MEANING, tol, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim

    def body(sample) -> float:
        a, b = sample
        m = 0.5 * (a + b)
        X = np.concatenate([a, b, m])
        V = probe.V(X)
        G = probe.G(X)
        E = probe.energy_scale(X, V, G)
        n = a.shape[0]
        Va, Vb, Vm = V[:n], V[n : 2 * n], V[2 * n :]
        Ga, Gb = G[:n], G[n : 2 * n]
        Ea, Eb, Em = E[:n], E[n : 2 * n], E[2 * n :]
        d = b - a
        nd = _norm(d)

        def pair(kind, extra=None):
            def describe(i):
                out = {"test": kind, "a": _row(a, i), "b": _row(b, i), "V(a)": float(Va[i]),
                       "V(b)": float(Vb[i]), "V(mid)": float(Vm[i])}
                if extra is not None:
                    out.update({k: float(v[i]) for k, v in extra.items()})
                return out
            return describe

        mid = 0.5 * (Va + Vb) - Vm
        worst = tr.offer("midpoint", _ratio(mid, 0.5 * (Ea + Eb) + Em) + tol, pair("midpoint", {"slack": mid}))
        fo1 = Vb - Va - np.sum(Ga * d, axis=-1)
        worst = min(worst, tr.offer("first_order", _ratio(fo1, Ea + Eb + _norm(Ga) * nd) + tol, pair("first_order(a)", {"slack": fo1})))
        fo2 = Va - Vb + np.sum(Gb * d, axis=-1)
        worst = min(worst, tr.offer("first_order", _ratio(fo2, Ea + Eb + _norm(Gb) * nd) + tol, pair("first_order(b)", {"slack": fo2})))
        if probe.has_hessian:
            Xh = np.concatenate([a, m])
            H = probe.H(Xh)
            lam = np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, -1, -2)))
            size = np.max(np.abs(lam), axis=-1)
            worst = min(worst, tr.offer(
                "hessian_psd", _ratio(lam[:, 0], size) + tol_h,
                lambda i: {"test": "hessian_psd", "x": _row(Xh, i), "lambda_min": float(lam[i, 0]),
                           "lambda_max": float(lam[i, -1])},
            ))
        return worst

    strat = vst.state_pairs(dim, batch, 1e-6 * length_scale, 1e4 * length_scale, 1e-8 * length_scale)
    _search(strat, body, examples, _seed(seed, "convexity"), tr)
    return _result("convexity", tr, probe, tol, _CONVEXITY_MEANING, t0, {"has_hessian": probe.has_hessian})


# ============================================================================ minimum at goal
_MINIMUM_MEANING = (
    "min of: tol - |V_d(0)|/E_ref (E_ref: energy scale at radius length_scale); "
    "1 - delta/(tol_x length_scale) with delta = |grad V_d(0)|/curvature the minimiser "
    "offset implied by the gradient at the goal (m/m); and, at sampled x != 0, "
    "(V_d(x) + |grad V_d(0)| |x|)/E(x) + tol (strictly V_d(x) > 0 for |x| >= 1e-3 length_scale)"
)


def check_minimum_at_goal(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    length_scale: float = 1.0,
) -> CheckResult:
    """V_d(0) = 0, grad V_d(0) = 0 and V_d(x) > 0 for x != 0 (the goal is the strict
    global minimum), each to a relative tolerance."""
    t0 = time.perf_counter()
    tol_v, tol_x, tol_p = TOLERANCES["goal_value"], TOLERANCES["goal_offset"], TOLERANCES["positivity"]
    probe, bad = _make_probe(policy, "minimum_at_goal", _MINIMUM_MEANING, tol_v, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim
    ell = float(length_scale)
    facts: dict[str, Any] = {}
    g0n = [0.0]
    V0 = [0.0]

    def goal():
        zero = np.zeros((1, dim))
        V0[0] = float(probe.V(zero)[0])
        g0 = probe.G(zero)[0]
        g0n[0] = float(np.linalg.norm(g0))
        rng = np.random.default_rng(_seed(seed, "minimum_at_goal:ring"))
        ring = np.concatenate([np.eye(dim), -np.eye(dim), vst._unit_rows(rng, 8, dim, 0.0)]) * ell
        Vr, Gr = probe.V(ring), probe.G(ring)
        E_ref = float(np.max(probe.energy_scale(ring, Vr, Gr)))
        facts.update({"V(0)": V0[0], "grad V(0)": g0.tolist(), "|grad V(0)|": g0n[0], "E_ref": E_ref})
        tr.offer("value_at_goal", np.array([tol_v - float(_ratio(abs(V0[0]), E_ref))]),
                 lambda i: {"x": [0.0] * dim, "V(0)": V0[0], "E_ref": E_ref})
        if g0n[0] == 0.0:
            delta = 0.0
        else:
            ghat = g0 / g0n[0]
            rho = tol_x * ell
            Gp = probe.G(np.stack([rho * ghat, -rho * ghat]))
            kappa = float(np.dot(ghat, Gp[0] - Gp[1]) / (2.0 * rho))
            delta = g0n[0] / kappa if kappa > 0 else math.inf
            facts["curvature_along_grad"] = kappa
            # descent probe along -grad V(0): a dip below V(0) is a minimum elsewhere
            ts = ell * 10.0 ** np.arange(-12.0, 1.0)
            Xd = -ts[:, None] * ghat[None]
            Vd, Gd = probe.V(Xd), probe.G(Xd)
            Ed = probe.energy_scale(Xd, Vd, Gd)
            pos = _positivity(Xd, Vd, Ed)
            tr.offer("positivity", pos, lambda i: {"x": _row(Xd, i), "V(x)": float(Vd[i]), "probe": "descent along -grad V(0)"})
        facts["implied_minimiser_offset"] = delta
        tr.offer("gradient_at_goal", np.array([1.0 - delta / (tol_x * ell)]),
                 lambda i: {"x": [0.0] * dim, "grad V(0)": g0.tolist(), "implied_minimiser_offset": delta})

    def _positivity(X, V, E):
        r = _norm(X)
        loose = _ratio(V + g0n[0] * r, E) + tol_p
        strict = np.where(V > 0.0, _ratio(V, E), np.minimum(_ratio(V, E), 0.0) - tol_p)
        return np.where(r >= 1e-3 * ell, strict, loose)

    def body(X) -> float:
        V, G = probe.V(X), probe.G(X)
        E = probe.energy_scale(X, V, G)
        return tr.offer("positivity", _positivity(X, V, E), lambda i: {"x": _row(X, i), "V(x)": float(V[i]), "E(x)": float(E[i])})

    _guarded(tr, goal)
    _search(vst.states(dim, batch, 1e-9 * ell, 1e4 * ell), body, examples, _seed(seed, "minimum_at_goal"), tr)
    return _result("minimum_at_goal", tr, probe, tol_v, _MINIMUM_MEANING, t0, {"goal": facts})


# ============================================================================ damping
_DAMPING_MEANING = (
    "min over velocities of lambda_min(D(v))/lambda_max(D(v)) - tau (tau = "
    f"{TOLERANCES['damping_ratio']:.1e}: definite beyond rounding) and of "
    "tol - ||D - D^T||_F/||D||_F (dimensionless)"
)


def check_damping_positive_definite(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    velocity_scale: float = 1.0,
    max_speed: float = 1e5,
) -> CheckResult:
    """D(v) symmetric and positive definite at v = 0, at axis-aligned velocities of every
    decade from 1e-8 to ``max_speed`` (x velocity_scale) and at hypothesis-drawn velocities
    with log-uniform magnitudes over that range."""
    t0 = time.perf_counter()
    tau, tol_s = TOLERANCES["damping_ratio"], TOLERANCES["damping_symmetry"]
    probe, bad = _make_probe(policy, "damping_positive_definite", _DAMPING_MEANING, tau, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim
    vs = float(velocity_scale)

    def evaluate(v) -> float:
        D = probe.D(v)
        Dt = np.swapaxes(D, -1, -2)
        asym = _ratio(np.linalg.norm(D - Dt, axis=(-2, -1)), np.linalg.norm(D, axis=(-2, -1)))
        lam = np.linalg.eigvalsh(0.5 * (D + Dt))
        ratio = _ratio(lam[:, 0], np.max(np.abs(lam), axis=-1))

        def describe(i):
            return {"v": _row(v, i), "|v|": float(np.linalg.norm(v[i])), "lambda_min": float(lam[i, 0]),
                    "lambda_max": float(lam[i, -1]), "asymmetry": float(asym[i])}

        w = tr.offer("positive_definite", ratio - tau, describe)
        return min(w, tr.offer("symmetric", tol_s - asym, describe))

    def fixed():
        decades = 10.0 ** np.arange(-8.0, math.log10(max_speed) + 1e-9)
        eye = np.eye(dim)
        axis = (decades[:, None, None] * np.concatenate([eye, -eye])[None]).reshape(-1, dim)
        rng = np.random.default_rng(_seed(seed, "damping_positive_definite:fixed"))
        rand = decades[:, None] * vst._unit_rows(rng, decades.size, dim, 0.0)
        evaluate(np.concatenate([np.zeros((1, dim)), axis, rand]) * vs)

    _guarded(tr, fixed)
    _search(vst.states(dim, batch, 1e-8 * vs, max_speed * vs, include_zero=True), evaluate, examples, _seed(seed, "damping_positive_definite"), tr)
    return _result("damping_positive_definite", tr, probe, tau, _DAMPING_MEANING, t0, {"max_speed": max_speed * vs})


# ============================================================================ action structure
_ACTION_MEANING = (
    "min of tol - |u + grad V_d + D(v) v| / (|u| + |grad V_d| + |D v| + F + 1e-3 F_ref) over (x, v) "
    "(batch and single-state calls), and of 1 - err/allowed for the directional "
    "derivative grad V_d.e against central differences of V_d (allowed: tol_fd |grad V_d| "
    "+ rounding at some step, or + twice the truncation bound (variation of grad V_d.e "
    "over the stencil) + rounding at the step where that is smallest); dimensionless"
)


def check_action_structure(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
    fd_points: int = 16,
) -> CheckResult:
    """action(x, v) = -grad V_d(x) - D(v) v (batched and single-state calls), and
    potential_grad consistent with central finite differences of potential."""
    t0 = time.perf_counter()
    tol, tol_fd = TOLERANCES["action"], TOLERANCES["finite_difference"]
    probe, bad = _make_probe(policy, "action_structure", _ACTION_MEANING, tol, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim
    ell = float(length_scale)
    steps = 10.0 ** -np.arange(1.0, 7.01, 1.5)  # relative FD steps 1e-1 .. 1e-7

    F_ref = [None]

    def body(sample) -> float:
        x, v, fd_seed = sample
        if F_ref[0] is None:
            F_ref[0] = probe.reference_force(ell, velocity_scale, _seed(seed, "action_structure:reference_force"))
        u = probe.U(x, v)
        g = probe.G(x)
        D = probe.D(v)
        Dv = np.einsum("bij,bj->bi", D, v)
        r = u + g + Dv
        scale = _norm(u) + _norm(g) + _norm(Dv) + probe.force_scale(x) + 1e-3 * F_ref[0]

        def describe(i):
            return {"x": _row(x, i), "v": _row(v, i), "action": _row(u, i),
                    "-grad V - D v": (-g[i] - Dv[i]).tolist(), "residual": float(np.linalg.norm(r[i]))}

        worst = tr.offer("action_equals_minus_grad_minus_Dv", tol - _ratio(_norm(r), scale), describe)
        # single-state calls (a compiled fast path may serve them)
        k = min(2, x.shape[0])
        single = np.stack([probe.U(x[i], v[i]) for i in range(k)])
        rs = single + g[:k] + Dv[:k]
        worst = min(worst, tr.offer(
            "single_state_action", tol - _ratio(_norm(rs), scale[:k]),
            lambda i: {"x": _row(x, i), "v": _row(v, i), "single_state_action": single[i].tolist(),
                       "batched_action": _row(u, i)},
        ))
        # gradient vs central differences of the potential
        m = min(fd_points, x.shape[0])
        rng = np.random.default_rng(fd_seed)
        xf = x[:m]
        e = vst._unit_rows(rng, m, dim, 0.2)
        delta = (_norm(xf) + 1e-3 * ell)[:, None] * steps[None]  # (m, S)
        Xp = xf[:, None, :] + delta[..., None] * e[:, None, :]
        Xm = xf[:, None, :] - delta[..., None] * e[:, None, :]
        Xpm = np.concatenate([Xp.reshape(-1, dim), Xm.reshape(-1, dim)])
        Vpm = probe.V(np.concatenate([Xpm, xf]))
        Gpm = probe.G(Xpm)
        ns = steps.size
        Vp = Vpm[: m * ns].reshape(m, ns)
        Vm = Vpm[m * ns : 2 * m * ns].reshape(m, ns)
        V0 = Vpm[2 * m * ns :]
        gf = g[:m]
        E = probe.energy_scale(xf, V0, gf)
        fd = (Vp - Vm) / (2.0 * delta)
        ge = np.sum(gf * e, axis=-1)
        gpe = np.sum(Gpm[: m * ns].reshape(m, ns, dim) * e[:, None], axis=-1)
        gme = np.sum(Gpm[m * ns :].reshape(m, ns, dim) * e[:, None], axis=-1)
        # truncation bound of a C^1 potential: the variation of grad V.e over the stencil
        trunc = np.maximum(np.abs(gpe - ge[:, None]), np.abs(gme - ge[:, None]))
        err = np.abs(fd - ge[:, None])
        rounding = 1e3 * EPS * (E[:, None] + np.abs(Vp) + np.abs(Vm)) / delta
        base = tol_fd * _norm(gf)[:, None]
        # (a) at the step where truncation + rounding is smallest, the difference must be
        # within twice that (kinks of V_d's curvature are allowed); (b) or at some step
        # within rounding alone. A gradient off by a factor fails both.
        rows = np.arange(m)
        opt = np.argmin(trunc + rounding, axis=-1)
        score_opt = 1.0 - _ratio(err[rows, opt], base[:, 0] + 2.0 * (trunc + rounding)[rows, opt])
        per_step = 1.0 - _ratio(err, base + rounding)
        score = np.maximum(score_opt, np.max(per_step, axis=-1))
        best = np.where(score_opt >= np.max(per_step, axis=-1), opt, np.argmax(per_step, axis=-1))
        worst = min(worst, tr.offer(
            "gradient_matches_finite_differences", score,
            lambda i: {"x": _row(xf, i), "direction": e[i].tolist(), "grad V.e": float(ge[i]),
                       "finite_difference": float(fd[i, best[i]]), "step": float(delta[i, best[i]])},
        ))
        return worst

    strat = st.tuples(
        vst.states(dim, batch, 1e-6 * ell, 1e4 * ell),
        vst.states(dim, batch, 1e-6 * velocity_scale, 1e4 * velocity_scale, include_zero=True),
        vst.seeds(),
    )
    _search(strat, body, examples, _seed(seed, "action_structure"), tr)
    return _result("action_structure", tr, probe, tol, _ACTION_MEANING, t0)


# ============================================================================ radial unboundedness
_RADIAL_MEANING = (
    "min over rays of: (V_d(r_{j+1} e) - V_d(r_j e))/(E_j + E_{j+1}) + tol (increasing); "
    "grad V_d.e/|grad V_d| - tol_slope at the three largest radii (positive slope); "
    "d log(V_d - V_d(0))/d log r - 0.5 at the largest radius (at least square-root growth; "
    "a convex V_d with its minimum at 0 has >= 1); dimensionless"
)


def check_radial_unboundedness(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 20,
    rays: int = 16,
    length_scale: float = 1.0,
    max_radius: float = 1e4,
) -> CheckResult:
    """V_d grows along rays: increasing on a log-spaced radius grid from 1e-3 to
    ``max_radius`` (x length_scale), with a positive radial slope and at least
    square-root growth at large radius."""
    t0 = time.perf_counter()
    tol, tol_s, rho_min = TOLERANCES["positivity"], TOLERANCES["radial_slope"], TOLERANCES["radial_growth"]
    probe, bad = _make_probe(policy, "radial_unboundedness", _RADIAL_MEANING, tol, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim
    ell = float(length_scale)
    top = math.log10(max_radius)
    nr = int(round(2 * (top + 3))) + 1
    V0 = [None]

    def body(sample) -> float:
        dirs, shift = sample
        if V0[0] is None:
            V0[0] = float(probe.V(np.zeros((1, dim)))[0])
        expo = -3.0 + 0.5 * (np.arange(nr) - 1 + shift)
        expo = np.minimum(expo, top)
        radii = ell * 10.0**expo
        X = radii[None, :, None] * dirs[:, None, :]  # (R, J, dim)
        R, J = X.shape[:2]
        flat = X.reshape(-1, dim)
        V = probe.V(flat).reshape(R, J)
        G = probe.G(flat).reshape(R, J, dim)
        E = probe.energy_scale(flat, V.ravel(), G.reshape(-1, dim)).reshape(R, J)
        dV = V[:, 1:] - V[:, :-1]
        mono = _ratio(dV, E[:, 1:] + E[:, :-1]) + tol
        worst = tr.offer("increasing", mono, lambda i: {
            "direction": _row(dirs, i // (J - 1)), "r_inner": float(radii[i % (J - 1)]),
            "r_outer": float(radii[i % (J - 1) + 1]), "V_inner": float(V.ravel()[i // (J - 1) * J + i % (J - 1)]),
            "V_outer": float(V.ravel()[i // (J - 1) * J + i % (J - 1) + 1])})
        slope = np.sum(G * dirs[:, None, :], axis=-1)
        cos = _ratio(slope, np.linalg.norm(G, axis=-1))[:, -3:]
        worst = min(worst, tr.offer("positive_slope", cos - tol_s, lambda i: {
            "direction": _row(dirs, i // 3), "radius": float(radii[J - 3 + i % 3]),
            "radial_slope": float(slope[i // 3, J - 3 + i % 3])}))
        rise = V[:, -1] - V0[0]
        growth = np.where(rise > 0, _ratio(slope[:, -1] * radii[-1], rise), -np.inf)
        worst = min(worst, tr.offer("growth", np.minimum(growth - rho_min, 1.0), lambda i: {
            "direction": _row(dirs, i), "radius": float(radii[-1]), "V": float(V[i, -1]),
            "log_slope": float(growth[i])}))
        return worst

    strat = st.tuples(vst.directions(dim, rays), st.floats(0.0, 1.0))
    _search(strat, body, examples, _seed(seed, "radial_unboundedness"), tr)
    return _result("radial_unboundedness", tr, probe, tol, _RADIAL_MEANING, t0, {"max_radius": max_radius * ell})


# ============================================================================ passivity
_PASSIVITY_MEANING = (
    "min of: tol - |dV/dt - (v.f - v.D v)| / (sum of |terms|) at sampled states of random "
    "Lagrangian systems (pointwise power identity, dV/dt = grad V_d.v + v.M a + v.Mdot v/2 "
    "with M a = u + f - C v); and (bound - R)/scale along RK4 trajectories (energy ledger "
    "R = H(t) - H(0) + dissipated, bound = safety * accumulated step-doubling error + tol scale); "
    "dimensionless"
)


def check_passivity(
    policy: Any,
    *,
    seed: int = 0,
    examples: int = 30,
    batch: int = 64,
    ledger_examples: int = 4,
    trajectories: int = 6,
    steps: int = 100,
    length_scale: float = 1.0,
    velocity_scale: float = 1.0,
) -> CheckResult:
    """Passivity dV/dt <= v^T f_ext for random fully actuated Lagrangian systems with
    random SPD configuration-dependent inertia (exact Christoffel Coriolis terms) and
    random passive contacts (springs, dampers, one-sided walls).

    (1) pointwise: the identity dV/dt = v^T f - v^T D(v) v at sampled states (the
    inequality slack dV/dt <= v^T f is reported in details); (2) ledger: along RK4
    trajectories with step doubling (h from the local stiffness, damping and Coriolis
    rates, refined when the visited states need it), R(t) = H(t) - H(0) + W(t) <=
    safety * (accumulated per-step error bound) + tol scale, with H = V_d + KE + E_env and
    W the energy dissipated by D and the contacts' dampers (see
    :class:`verify.systems.LedgerRun`).
    """
    t0 = time.perf_counter()
    tol, tol_l, safety = TOLERANCES["power_identity"], TOLERANCES["ledger"], TOLERANCES["ledger_safety"]
    probe, bad = _make_probe(policy, "passivity", _PASSIVITY_MEANING, tol, t0)
    if bad is not None:
        return bad
    tr = _Tracker()
    dim = probe.dim
    ell, vs = float(length_scale), float(velocity_scale)
    ledger_info: dict[str, Any] = {"runs": 0, "worst_residual": -math.inf, "worst_error_bound": 0.0,
                                   "initial_steps": [], "accepted_steps": 0, "rejected_steps": 0}
    local_tol = TOLERANCES["ledger_local"]
    skew = [0.0]

    def pointwise(sample) -> float:
        system, x, v = sample
        u = probe.U(x, v)
        g = probe.G(x)
        D = probe.D(v)
        t = system.dynamics_terms(x, v, u)
        skew[0] = max(skew[0], system.inertia.skew_defect(x[:4], v[:4]))
        if skew[0] > 1e-9:
            raise RuntimeError(f"verify.systems: dM/dt - 2C is not skew-symmetric (defect {skew[0]:.2e})")
        gv = np.sum(g * v, axis=-1)
        Ma = np.einsum("bij,bj->bi", t["M"], t["a"])
        vMa = np.sum(v * Ma, axis=-1)
        vMdv = 0.5 * np.einsum("bi,bij,bj->b", v, t["Mdot"], v)
        dVdt = gv + vMa + vMdv
        vf = np.sum(v * t["f"], axis=-1)
        vDv = np.einsum("bi,bij,bj->b", v, D, v)
        vu = np.sum(v * u, axis=-1)
        vCv = np.einsum("bi,bij,bj->b", v, t["C"], v)
        res = dVdt - (vf - vDv)
        scale = np.abs(gv) + np.abs(vMa) + np.abs(vMdv) + np.abs(vf) + np.abs(vDv) + np.abs(vu) + np.abs(vCv)

        def describe(i):
            return {"x": _row(x, i), "v": _row(v, i), "dV/dt": float(dVdt[i]), "v.f": float(vf[i]),
                    "v.D.v": float(vDv[i]), "residual": float(res[i]), "system": system.description}

        worst = tr.offer("power_identity", tol - _ratio(np.abs(res), scale), describe)
        ineq = _ratio(vf - dVdt, scale) + tol
        tr.sub["power_inequality"] = min(tr.sub.get("power_inequality", math.inf), float(np.min(ineq)))
        return worst

    def ledger(sample) -> float:
        system, x0, v0 = sample
        h = _time_step(probe, system, x0, v0, ell)
        run = system.simulate_ledger(_Counted(probe), x0, v0, h, steps * h, local_tol=local_tol,
                                     max_iterations=8 * steps)
        ledger_info["runs"] += 1
        ledger_info["initial_steps"].append(h)
        ledger_info["accepted_steps"] += int(run.accepted.sum())
        ledger_info["rejected_steps"] += run.rejected
        if not run.finite:
            return tr.offer("ledger", np.array([-1.0]), lambda i: {
                "x0": x0.tolist(), "v0": v0.tolist(), "h0": h,
                "reason": f"simulation diverged: {run.error}", "system": system.description})
        R, Eb, S = run.residual, run.error_bound, run.scale
        marg = _ratio(safety * Eb + tol_l * S - R, S)
        ledger_info["worst_residual"] = max(ledger_info["worst_residual"], float(np.max(_ratio(R, S))))
        ledger_info["worst_error_bound"] = max(ledger_info["worst_error_bound"], float(np.max(_ratio(Eb, S))))
        return tr.offer("ledger", marg, lambda i: {
            "x0": _row(x0, int(run.traj[i])), "v0": _row(v0, int(run.traj[i])), "t": float(run.times[i]),
            "h0": h, "ledger_residual": float(R[i]), "integration_error_bound": float(Eb[i]),
            "energy_scale": float(S[i]), "system": system.description})

    sys_strat = vst.systems(dim, length_scale=ell)
    pw = st.tuples(sys_strat, vst.states(dim, batch, 1e-4 * ell, 1e3 * ell), vst.states(dim, batch, 1e-4 * vs, 1e3 * vs))
    _search(pw, pointwise, examples, _seed(seed, "passivity:pointwise"), tr)
    lg = st.tuples(sys_strat, vst.states(dim, trajectories, 1e-2 * ell, 3.0 * ell, explicit=1),
                   vst.states(dim, trajectories, 1e-2 * vs, 3.0 * vs, explicit=1))
    _search(lg, ledger, ledger_examples, _seed(seed, "passivity:ledger"), tr)
    details = {"ledger": ledger_info, "coriolis_skew_defect": skew[0]}
    return _result("passivity", tr, probe, tol, _PASSIVITY_MEANING, t0, details)


class _Counted:
    """Adapter that routes the simulator's policy calls through a probe (validation and
    evaluation counts)."""

    def __init__(self, probe: _Probe):
        self.p = probe

    def action(self, x, v):
        return self.p.U(x, v)

    def damping(self, v):
        return self.p.D(v)

    def potential(self, x):
        return self.p.V(x)


def _curvature(probe: _Probe, X: np.ndarray, ell: float) -> float:
    """Largest curvature of V_d at states X (N/m): the Hessian's top eigenvalue where a
    Hessian exists, else central differences of the gradient along random directions."""
    if probe.has_hessian:
        H = probe.H(X)
        return float(np.max(np.abs(np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, -1, -2))))))
    rng = np.random.default_rng(0)
    e = vst._unit_rows(rng, X.shape[0], X.shape[1], 0.0)
    d = (1e-4 * (_norm(X) + 1e-2 * ell))[:, None]
    G = probe.G(np.concatenate([X + d * e, X - d * e]))
    n = X.shape[0]
    return float(np.max(_norm(G[:n] - G[n:]) / (2.0 * d[:, 0])))


def _time_step(probe: _Probe, system, x0: np.ndarray, v0: np.ndarray, ell: float) -> float:
    """RK4 step (s) from the fastest rate at the initial states: sqrt(stiffness / mass),
    damping / mass and the Coriolis rate |v| |dM/dx| / mass."""
    M, dM = system.inertia.mass_and_derivative(x0)
    m_min = float(np.min(np.linalg.eigvalsh(M)[:, 0]))
    V = probe.V(x0)
    ke = 0.5 * np.einsum("bi,bij,bj->b", v0, M, v0)
    H0 = float(np.max(np.abs(V) + ke + system.environment.energy(x0)))
    kappa = _curvature(probe, x0, ell) + system.environment.stiffness_bound(2.0 * H0)
    D = probe.D(v0)
    lam_d = float(np.max(np.linalg.eigvalsh(0.5 * (D + np.swapaxes(D, -1, -2)))))
    env = system.environment
    lam_env = float(np.max(np.linalg.eigvalsh(env.damper))) if env.damper.size else 0.0
    if env.wall_damping.size:
        s = np.cbrt(3.0 * 2.0 * H0 / env.wall_stiffness)
        lam_env += float(np.sum(env.wall_damping * s))
    v_max = math.sqrt(2.0 * 2.0 * H0 / m_min)
    rate = max(
        math.sqrt(max(kappa, 0.0) / m_min),
        (lam_d + lam_env) / m_min,
        v_max * float(np.max(np.abs(dM))) * M.shape[-1] / m_min,
        1e-12,
    )
    return 0.05 / rate


# ============================================================================ activation facts
_ACTIVATION_MEANING = (
    "min over sampled pre-activations y of normalised slacks of the declared facts "
    "(value/slope at zero, g' and g'' against finite differences, convexity, "
    "monotonicity, slope and curvature bounds), each >= 0 when the declaration holds"
)


def check_activation(activation: Any, *, seed: int = 0, examples: int = 20, batch: int = 256) -> CheckResult:
    """Check an Activation's declared facts against its behaviour: g(0) and g'(0) equal
    the declared values; g' and g'' agree with finite differences of g and g' (best of
    central/one-sided differences at several steps, so kinks of g'' are allowed); if
    declared convex: g'' >= 0, midpoint and first-order inequalities; if declared
    nondecreasing: g' >= 0 and g increasing on sorted samples; |g'| <= slope_bound and
    g'' <= curvature_bound where declared."""
    t0 = time.perf_counter()
    tol = 1e-9
    tr = _Tracker()
    evals = [0]
    act = activation

    def call(fn, y):
        evals[0] += y.size
        try:
            out = np.asarray(fn(y), dtype=np.float64)
        except Exception as exc:  # noqa: BLE001
            raise PolicyEvaluationError(f"activation {act.name!r} raised {type(exc).__name__}: {exc}") from exc
        if out.shape != y.shape or not np.isfinite(out).all():
            raise PolicyEvaluationError(f"activation {act.name!r}: malformed or non-finite output")
        return out

    def evaluate(y: np.ndarray) -> float:
        y = np.sort(y)
        g, dg, d2 = call(act.g, y), call(act.dg, y), call(act.d2g, y)
        worst = math.inf

        def at(i, **kw):
            return {"y": float(y[i]), "g": float(g[i]), "g'": float(dg[i]), "g''": float(d2[i]), **kw}

        # derivatives against finite differences (best of several steps and stencils).
        # Allowances: relative 1e-6, rounding, and the truncation bound of a C^1 function
        # (the variation of the derivative over the stencil), so kinks of g'' are allowed.
        steps = (np.abs(y) + 1e-6)[:, None] * 10.0 ** -np.arange(2.0, 10.0, 2.0)[None]
        Y = np.concatenate([(y[:, None] + steps).ravel(), (y[:, None] - steps).ravel()])
        GY, DY, CY = call(act.g, Y), call(act.dg, Y), call(act.d2g, Y)
        n = steps.size
        gp, gm = GY[:n].reshape(steps.shape), GY[n:].reshape(steps.shape)
        dp, dm = DY[:n].reshape(steps.shape), DY[n:].reshape(steps.shape)
        cp, cm = CY[:n].reshape(steps.shape), CY[n:].reshape(steps.shape)
        slope_scale = max(float(np.max(np.abs(dg))), float(np.max(np.abs(DY))), 1e-300)
        curv_scale = max(float(np.max(np.abs(d2))), float(np.max(np.abs(CY))), 1e-300)
        fd1 = (gp - gm) / (2 * steps)
        trunc1 = np.maximum(np.abs(dp - dg[:, None]), np.abs(dm - dg[:, None]))
        allow1 = (1e-6 * (np.abs(dg)[:, None] + np.abs(fd1)) + trunc1
                  + 1e3 * EPS * (np.abs(gp) + np.abs(gm)) / steps + 1e-12 * slope_scale)
        s1 = np.max(1.0 - _ratio(np.abs(fd1 - dg[:, None]), allow1), axis=-1)
        worst = min(worst, tr.offer("slope_matches_finite_differences", s1, lambda i: at(i)))
        cands = np.stack([(dp - dm) / (2 * steps), (dp - dg[:, None]) / steps, (dg[:, None] - dm) / steps])
        trunc2 = np.maximum(np.abs(cp - d2[:, None]), np.abs(cm - d2[:, None]))[None]
        allow2 = (1e-6 * (np.abs(d2)[None, :, None] + np.abs(cands)) + trunc2
                  + 1e3 * EPS * (np.abs(dp) + np.abs(dm) + np.abs(dg)[:, None])[None] / steps[None] + 1e-12 * curv_scale)
        s2 = np.max(1.0 - _ratio(np.abs(cands - d2[None, :, None]), allow2), axis=(0, 2))
        worst = min(worst, tr.offer("curvature_matches_finite_differences", s2, lambda i: at(i)))
        # absolute floor relative to the activation's own magnitude at |y| = 1 (so that
        # e.g. a derivative of 0 where the true one is 1e-209 is not a violation)
        floor = 1e-12 * unit_scale
        if act.convex:
            worst = min(worst, tr.offer("convex_curvature", _ratio(d2, np.abs(d2) + np.abs(dg) / (np.abs(y) + 1e-300)) + tol, lambda i: at(i)))
            a, b = y[:-1], y[1:][::-1]
            m = 0.5 * (a + b)
            ga, gb, gm_ = call(act.g, a), call(act.g, b), call(act.g, m)
            sc = np.abs(ga) + np.abs(gb) + 2 * np.abs(gm_) + floor / tol
            worst = min(worst, tr.offer("convex_midpoint", _ratio(0.5 * (ga + gb) - gm_, sc) + tol, lambda i: at(i, pair=[float(a[i]), float(b[i])])))
            dga = call(act.dg, a)
            fo = gb - ga - dga * (b - a)
            sc = np.abs(ga) + np.abs(gb) + np.abs(dga * (b - a)) + floor / tol
            worst = min(worst, tr.offer("convex_first_order", _ratio(fo, sc) + tol, lambda i: at(i, pair=[float(a[i]), float(b[i])])))
        if act.nondecreasing:
            worst = min(worst, tr.offer("nondecreasing_slope", _ratio(dg, np.abs(dg) + np.abs(g) / (np.abs(y) + 1e-300)) + tol, lambda i: at(i)))
            inc = np.diff(g)
            sc = np.abs(g[1:]) + np.abs(g[:-1]) + floor / tol
            worst = min(worst, tr.offer("nondecreasing_values", _ratio(inc, sc) + tol, lambda i: at(i + 1, previous=float(y[i]))))
        if act.slope_bound is not None:
            worst = min(worst, tr.offer("slope_bound", _ratio(act.slope_bound * (1 + tol) - np.abs(dg), abs(act.slope_bound) + np.abs(dg)), lambda i: at(i, bound=act.slope_bound)))
        if act.curvature_bound is not None:
            worst = min(worst, tr.offer("curvature_bound", _ratio(act.curvature_bound * (1 + tol) - d2, abs(act.curvature_bound) + np.abs(d2)), lambda i: at(i, bound=act.curvature_bound)))
        return worst

    unit = np.array([-1.0, 1.0])
    unit_scale = 0.0

    def zero():
        nonlocal unit_scale
        unit_scale = float(np.max(np.abs(call(act.g, unit))) + np.max(np.abs(call(act.dg, unit))))
        z = np.zeros(1)
        g0, d0 = float(call(act.g, z)[0]), float(call(act.dg, z)[0])
        tr.offer("value_at_zero", np.array([tol - abs(g0 - act.value_at_zero) / (1.0 + abs(act.value_at_zero))]),
                 lambda i: {"y": 0.0, "g(0)": g0, "declared": act.value_at_zero})
        tr.offer("slope_at_zero", np.array([tol - abs(d0 - act.slope_at_zero) / (1.0 + abs(act.slope_at_zero))]),
                 lambda i: {"y": 0.0, "g'(0)": d0, "declared": act.slope_at_zero})
        d = float(act.params.get("smoothing", 1.0))
        grid = np.concatenate([[0.0], d * np.array([0.25, 0.5, 1.0, 2.0]), 10.0 ** np.arange(-10.0, 5.0)])
        evaluate(np.concatenate([grid, -grid[1:]]))

    _guarded(tr, zero)
    _search(vst.states(1, batch, 1e-10, 1e4, include_zero=True).map(lambda a: a[:, 0]), evaluate, examples, _seed(seed, "activation"), tr)

    declared = {"convex": act.convex, "nondecreasing": act.nondecreasing, "value_at_zero": act.value_at_zero,
                "slope_at_zero": act.slope_at_zero, "slope_bound": act.slope_bound, "curvature_bound": act.curvature_bound}
    return _result("activation", tr, None, tol, _ACTIVATION_MEANING, t0, {"activation": act.name, "declared": declared},
                   evaluations=evals[0])
