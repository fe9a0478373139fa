"""Behavioural checks of verify.properties: each passes correct policies (including
extreme parameter magnitudes) and fails on a targeted violation; the random systems
and strategies they rely on are right."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import broken_policies as bp
import es_impedance as es
import verify
from verify import strategies as vst
from verify import systems

SMALL = dict(examples=6)
CHECKS = {
    "convexity": verify.check_convexity,
    "minimum_at_goal": verify.check_minimum_at_goal,
    "damping_positive_definite": verify.check_damping_positive_definite,
    "action_structure": verify.check_action_structure,
    "radial_unboundedness": verify.check_radial_unboundedness,
    "passivity": verify.check_passivity,
}
CHEAP = [n for n in CHECKS if n != "passivity"]


class Foreign:
    """A hand-written protocol policy from callables (no potential_hessian unless given)."""

    def __init__(self, dim, V, G, D, U=None, H=None):
        self.dim = dim
        self._V, self._G, self._D, self._U = V, G, D, U
        if H is not None:
            self.potential_hessian = H

    def potential(self, x):
        return self._V(np.asarray(x, dtype=np.float64))

    def potential_grad(self, x):
        return self._G(np.asarray(x, dtype=np.float64))

    def damping(self, v):
        return self._D(np.asarray(v, dtype=np.float64))

    def action(self, x, v):
        x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
        if self._U is not None:
            return self._U(x, v)
        return -self.potential_grad(x) - np.einsum("...ij,...j->...i", self.damping(v), v)


class NoHessian:
    """Forwards the protocol of ``policy`` but hides potential_hessian."""

    def __init__(self, policy):
        self.p = policy
        self.dim = policy.dim

    def potential(self, x):
        return self.p.potential(x)

    def potential_grad(self, x):
        return self.p.potential_grad(x)

    def damping(self, v):
        return self.p.damping(v)

    def action(self, x, v):
        return self.p.action(x, v)


def const_damping(D):
    return lambda v: np.broadcast_to(D, v.shape + (D.shape[0],)).copy()


K2 = np.array([[2.0, 0.3], [0.3, 1.0]])
D2 = np.array([[0.5, 0.1], [0.1, 0.4]])


def quadratic(dim=2, K=K2, D=D2, shift=None, offset=0.0):
    c = np.zeros(dim) if shift is None else np.asarray(shift, dtype=np.float64)
    V = lambda x: 0.5 * np.einsum("...i,ij,...j->...", x - c, K, x - c) - 0.5 * c @ K @ c + offset
    G = lambda x: (x - c) @ K.T
    return Foreign(dim, V, G, const_damping(D))


# ----------------------------------------------------------------------------- passes
@pytest.mark.parametrize("name", list(CHECKS))
@pytest.mark.parametrize("make", [lambda: es.ESPolicy(3, (8, 8), (6, 6), seed=2), bp.spring_damper], ids=["es", "spring"])
def test_correct_policies_pass_every_check(make, name):
    kw = dict(SMALL, ledger_examples=1) if name == "passivity" else SMALL
    r = CHECKS[name](make(), **kw)
    assert r.passed, r.message
    assert r.margin >= 0 and r.name == name and r.evaluations > 0 and r.examples >= 1


@settings(max_examples=8, suppress_health_check=[HealthCheck.nested_given, HealthCheck.too_slow])
@given(vst.es_policies(dims=(1, 3), icnn_widths=(1, 8), damping_widths=(1, 6), biased=None,
                       activation_names=("smooth_relu", "softplus")), st.integers(0, 100))
def test_no_false_alarms_on_extreme_es_policies(pi, seed):
    for name in CHEAP:
        r = CHECKS[name](pi, seed=seed, examples=4)
        assert r.passed, (name, r.message, r.counterexample, pi.config())


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_uniformly_scaled_weights_pass(scale):
    pi = es.ESPolicy(2, (8, 8), (6, 6), seed=5)
    pi.set_params(pi.get_params() * scale)
    for name in CHECKS:
        kw = dict(SMALL, ledger_examples=1) if name == "passivity" else SMALL
        r = CHECKS[name](pi, **kw)
        assert r.passed, (name, r.message, r.counterexample)


# ----------------------------------------------------------------------------- convexity
def test_convexity_midpoint_and_first_order_catch_negative_z_weight_without_hessian():
    r = verify.check_convexity(NoHessian(bp.negative_z_weight()))
    assert not r.passed
    assert "hessian_psd" not in r.details["sub_margins"]
    assert min(r.details["sub_margins"]["midpoint"], r.details["sub_margins"]["first_order"]) < 0
    ce = r.counterexample
    assert set(ce) >= {"a", "b", "V(a)", "V(b)"}


def test_convexity_fails_on_double_well():
    V = lambda x: (np.sum(x * x, -1) - 1.0) ** 2
    G = lambda x: 4.0 * (np.sum(x * x, -1) - 1.0)[..., None] * x
    r = verify.check_convexity(Foreign(2, V, G, const_damping(D2)), **SMALL)
    assert not r.passed and r.margin < -1e-3


def test_convexity_hessian_catches_concave_direction():
    H = lambda x: np.broadcast_to(np.diag([1.0, -0.5]), x.shape + (2,)).copy()
    pol = Foreign(2, lambda x: 0.5 * x[..., 0] ** 2 - 0.25 * x[..., 1] ** 2,
                  lambda x: x * np.array([1.0, -0.5]), const_damping(D2), H=H)
    r = verify.check_convexity(pol, **SMALL)
    assert not r.passed and r.details["sub_margins"]["hessian_psd"] < 0


# ----------------------------------------------------------------------------- minimum at goal
def test_minimum_at_goal_tolerance_is_one_micro_length_scale():
    assert verify.check_minimum_at_goal(quadratic(shift=[1e-9, 0.0]), **SMALL).passed
    r = verify.check_minimum_at_goal(quadratic(shift=[1e-3, -2e-3]), **SMALL)
    assert not r.passed
    assert r.details["sub_margins"]["gradient_at_goal"] < 0
    assert r.details["sub_margins"]["positivity"] < 0  # V_d < 0 near the true minimum
    # |grad V(0)| / curvature along the gradient: the offset of the minimiser, roughly
    assert 0.5 < r.details["goal"]["implied_minimiser_offset"] / math.hypot(1e-3, 2e-3) < 2.0
    # in units of a larger length scale the same offset is acceptable
    assert verify.check_minimum_at_goal(quadratic(shift=[1e-3, -2e-3]), length_scale=1e4, **SMALL).passed


def test_minimum_at_goal_fails_on_nonzero_value_at_goal():
    r = verify.check_minimum_at_goal(quadratic(offset=1e-3), **SMALL)
    assert not r.passed and r.details["sub_margins"]["value_at_goal"] < 0


def test_minimum_at_goal_fails_on_uncentred_fixture_behaviourally():
    r = verify.check_minimum_at_goal(bp.uncentred_biases(), **SMALL)
    assert not r.passed
    assert r.details["sub_margins"]["value_at_goal"] < 0 and r.details["sub_margins"]["gradient_at_goal"] < 0


def test_policy_that_refuses_to_act_fails_with_the_reason():
    pi = es.ESPolicy(2, (4,), (4,), icnn_bias=True, recenter="manual")
    r = verify.check_minimum_at_goal(pi, **SMALL)
    assert not r.passed
    assert "NotCenteredError" in r.message and "could not be evaluated" in r.message


# ----------------------------------------------------------------------------- damping
def test_damping_check_catches_semidefinite_quirk_at_zero_velocity():
    r = verify.check_damping_positive_definite(bp.semidefinite_damping(), **SMALL)
    assert not r.passed and r.details["sub_margins"]["positive_definite"] < 0
    assert abs(r.counterexample["lambda_min"]) <= 1e-12 * max(1.0, abs(r.counterexample["lambda_max"]))


def test_damping_check_needs_large_speeds_for_the_fading_fixture():
    pi = bp.indefinite_damping_at_speed()
    assert verify.check_damping_positive_definite(pi, max_speed=1e3, **SMALL).passed
    r = verify.check_damping_positive_definite(pi, **SMALL)
    assert not r.passed
    assert r.counterexample["|v|"] > 2e3 and r.counterexample["lambda_min"] < 0


def test_damping_check_catches_asymmetry():
    A = np.array([[1.0, 0.5], [-0.5, 1.0]])
    r = verify.check_damping_positive_definite(Foreign(2, None, None, const_damping(A)), **SMALL)
    assert not r.passed and r.details["sub_margins"]["symmetric"] < 0


# ----------------------------------------------------------------------------- action structure
def test_action_structure_catches_rotational_term():
    r = verify.check_action_structure(bp.non_gradient_action(), **SMALL)
    assert not r.passed and r.details["sub_margins"]["action_equals_minus_grad_minus_Dv"] < -0.01


def test_action_structure_catches_gradient_inconsistent_with_potential():
    V = lambda x: 0.5 * np.einsum("...i,ij,...j->...", x, K2, x)
    G = lambda x: 1.01 * x @ K2.T  # 1 % off; the action uses it consistently
    r = verify.check_action_structure(Foreign(2, V, G, const_damping(D2)), **SMALL)
    assert not r.passed
    assert r.details["sub_margins"]["gradient_matches_finite_differences"] < 0
    assert r.details["sub_margins"]["action_equals_minus_grad_minus_Dv"] >= 0


def test_action_structure_catches_damping_that_differs_from_the_one_applied():
    pol = quadratic()
    pol._U = lambda x, v: -x @ K2.T - v @ (1.5 * D2).T
    r = verify.check_action_structure(pol, **SMALL)
    assert not r.passed and r.details["sub_margins"]["action_equals_minus_grad_minus_Dv"] < 0


# ----------------------------------------------------------------------------- radial unboundedness
def test_radial_unboundedness_fails_on_bounded_potential():
    V = lambda x: 1.0 - np.exp(-0.5 * np.sum(x * x, -1))
    G = lambda x: x * np.exp(-0.5 * np.sum(x * x, -1))[..., None]
    r = verify.check_radial_unboundedness(Foreign(2, V, G, const_damping(D2)), **SMALL)
    assert not r.passed
    assert min(r.details["sub_margins"]["positive_slope"], r.details["sub_margins"]["growth"]) < 0


def test_radial_unboundedness_fails_on_saturating_growth():
    # V = r^2 / (1 + r): increasing with positive slope everywhere but ~ linear; passes.
    # V = r^2 / (1 + r^2): bounded, slope -> 0: fails the growth criterion.
    def make(f, df):
        def V(x):
            return f(np.linalg.norm(x, axis=-1))

        def G(x):
            r = np.linalg.norm(x, axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(r[..., None] > 0, df(r)[..., None] * x / np.where(r > 0, r, 1.0)[..., None], 0.0)

        return Foreign(2, V, G, const_damping(D2))

    ok = make(lambda r: r * r / (1 + r), lambda r: (r * r + 2 * r) / (1 + r) ** 2)
    assert verify.check_radial_unboundedness(ok, **SMALL).passed
    bad = make(lambda r: r * r / (1 + r * r), lambda r: 2 * r / (1 + r * r) ** 2)
    r = verify.check_radial_unboundedness(bad, **SMALL)
    assert not r.passed and r.details["sub_margins"]["growth"] < 0


# ----------------------------------------------------------------------------- passivity
def energy_injecting(gain=1.5):
    """Reports D but applies (1 - gain) D: net negative damping, v^T u injects energy."""
    pol = quadratic()
    pol._U = lambda x, v: -x @ K2.T + (gain - 1.0) * v @ D2.T
    return pol


def test_passivity_ledger_alone_catches_energy_injection():
    r = verify.check_passivity(energy_injecting(), examples=0, ledger_examples=2)
    assert not r.passed
    assert set(r.details["sub_margins"]) == {"ledger", "ledger_inequality"}  # trajectories only
    assert r.details["sub_margins"]["ledger"] < -1e-3
    ce = r.counterexample
    assert ce["ledger_residual"] > ce["integration_error_bound"] and ce["t"] > 0


def test_passivity_pointwise_identity_alone_catches_injection_and_curl():
    for pol in (energy_injecting(), bp.non_gradient_action()):
        r = verify.check_passivity(pol, examples=6, ledger_examples=0)
        assert not r.passed
        assert r.details["sub_margins"]["power_identity"] < 0
        assert r.details["sub_margins"]["power_inequality"] < 0  # dV/dt > v.f somewhere


def test_passivity_ledger_catches_rotational_fixture():
    r = verify.check_passivity(bp.non_gradient_action(), examples=0, ledger_examples=2)
    assert not r.passed and r.details["sub_margins"]["ledger"] < 0


def test_passivity_ledger_is_quiet_for_kinked_potentials():
    # a small smoothing makes the ICNN's Hessian jump: the adaptive ledger must stay quiet
    pi = es.ESPolicy(2, (8, 8), (4,), seed=7, smoothing=1e-4)
    pi.set_params(pi.get_params() * 3.0)
    r = verify.check_passivity(pi, examples=2, ledger_examples=3)
    assert r.passed, (r.message, r.counterexample)
    assert r.details["ledger"]["worst_error_bound"] < 1e-5


# ----------------------------------------------------------------------------- activation facts
@pytest.mark.parametrize("act", [es.smooth_relu(1e-3), es.smooth_relu(0.01), es.smooth_relu(1.0), es.softplus()],
                         ids=lambda a: f"{a.name}{a.params}")
def test_builtin_activations_match_their_declarations(act):
    r = verify.check_activation(act, examples=5)
    assert r.passed, (r.message, r.counterexample)


def _variant(base: es.Activation, **changes) -> es.Activation:
    fields = dict(name=base.name, params=base.params, g=base.g, dg=base.dg, d2g=base.d2g, torch_g=base.torch_g,
                  convex=base.convex, nondecreasing=base.nondecreasing, value_at_zero=base.value_at_zero,
                  slope_at_zero=base.slope_at_zero, slope_bound=base.slope_bound,
                  curvature_bound=base.curvature_bound)
    fields.update(changes)
    return es.Activation(**fields)


@pytest.mark.parametrize(
    "act, criterion",
    [
        (bp.square_activation_object(nondecreasing=True), "nondecreasing"),
        (_variant(es.softplus(), dg=lambda y: 2.0 * es.softplus().dg(y), slope_at_zero=1.0, slope_bound=2.0),
         "slope_matches_finite_differences"),
        (_variant(es.smooth_relu(), value_at_zero=0.1), "value_at_zero"),
        (_variant(es.smooth_relu(), curvature_bound=10.0), "curvature_bound"),
        (_variant(es.softplus(), g=lambda y: -np.logaddexp(0.0, y), dg=lambda y: -es.softplus().dg(y),
                  d2g=lambda y: -es.softplus().d2g(y), value_at_zero=-math.log(2), slope_at_zero=-0.5), "convex"),
    ],
    ids=["lying_monotone", "wrong_slope", "wrong_value", "wrong_curvature_bound", "concave"],
)
def test_activation_check_catches_false_declarations(act, criterion):
    r = verify.check_activation(act, examples=5)
    assert not r.passed
    assert any(k.startswith(criterion) and v < 0 for k, v in r.details["sub_margins"].items()), r.details["sub_margins"]


def test_square_activation_declared_honestly_passes_the_declaration_check():
    # honest declarations (not nondecreasing) pass; certify rejects it structurally
    assert verify.check_activation(bp.square_activation_object(), examples=5).passed


# ----------------------------------------------------------------------------- systems
@settings(max_examples=10)
@given(vst.inertias(3), vst.states(3, 8, 1e-3, 1e2), vst.states(3, 8, 1e-3, 1e2))
def test_inertia_derivative_coriolis_and_skew_symmetry(inertia, x, v):
    M, dM = inertia.mass_and_derivative(x)
    assert np.all(np.linalg.eigvalsh(M)[:, 0] >= inertia.m0 * (1 - 1e-9))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6 * inertia.ell[k]
        fd = (inertia.mass(x + e) - inertia.mass(x - e)) / (2 * e[k])
        assert np.allclose(fd, dM[..., k], rtol=1e-5, atol=1e-6 * np.abs(M).max() / inertia.ell[k])
    assert inertia.skew_defect(x, v) < 1e-12
    C = inertia.coriolis_from(dM, v)
    Mdot = inertia.mass_dot_from(dM, v)
    scale = (np.abs(Mdot).max() + np.abs(C).max()) * np.max(np.sum(v * v, -1))
    assert np.allclose(np.einsum("bi,bij,bj->b", v, Mdot - 2 * C, v), 0.0, atol=1e-12 * scale + 1e-300)


@settings(max_examples=10)
@given(vst.environments(3), vst.states(3, 8, 1e-3, 10.0), vst.states(3, 8, 1e-3, 10.0))
def test_environment_is_passive_and_conservative_part_is_a_gradient(env, x, v):
    f_cons = env.force(x, np.zeros_like(v))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        dE = (env.energy(x + e) - env.energy(x - e)) / 2e-6
        assert np.allclose(-dE, f_cons[:, k], rtol=1e-5, atol=1e-6 * (1 + np.abs(f_cons).max()))
    P = env.dissipation(x, v)
    assert np.all(P >= 0)
    assert np.allclose(-np.sum(v * (env.force(x, v) - f_cons), -1), P, rtol=1e-9, atol=1e-12 * (1 + P.max()))


def test_ledger_of_exact_spring_damper_is_within_its_error_bound():
    rng = np.random.default_rng(0)
    system = systems.random_system(rng, 3, n_springs=1, n_walls=1)
    pol = bp.spring_damper()
    x0, v0 = rng.standard_normal((4, 3)), rng.standard_normal((4, 3))
    run = system.simulate_ledger(pol, x0, v0, 0.05, 3.0)
    assert run.finite and run.reached.all()
    assert np.all(np.abs(run.residual) <= 2 * run.error_bound + 1e-9 * run.scale)


# ----------------------------------------------------------------------------- strategies
@settings(max_examples=15)
@given(vst.states(3, 40, 1e-6, 1e4, include_zero=True))
def test_state_strategy_magnitudes(X):
    r = np.linalg.norm(X, axis=-1)
    assert X.shape == (40, 3) and r[-1] == 0
    assert np.all((r[:-1] >= 1e-6 * (1 - 1e-9)) & (r[:-1] <= 1e4 * (1 + 1e-9)))


@settings(max_examples=5, suppress_health_check=[HealthCheck.too_slow])
@given(vst.es_policies(dims=(2, 2), icnn_widths=(2, 3), damping_widths=(2, 3)))
def test_policy_strategy_builds_valid_policies(pi):
    assert isinstance(pi, es.ESPolicy) and pi.dim == 2 and pi.centering.ready


# ----------------------------------------------------------------------------- results
def test_check_result_round_trips_and_sanitises_non_finite_values():
    r = verify.CheckResult("x", False, float("-inf"), 1e-9, "m", {"a": np.array([1.0, np.inf])}, 3, 0.1, "msg",
                           {"k": (np.float64(np.nan), 2)})
    assert math.isfinite(r.margin) and r.margin < 0
    assert r.counterexample == {"a": [1.0, "inf"]} and r.details == {"k": ["nan", 2]}
    assert verify.CheckResult.from_dict(r.to_dict()) == r
