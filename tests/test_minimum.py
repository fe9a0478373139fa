"""locate_minimum: the exact convex program for the ICNN minimum, and re-centring.

Oracle: multi-start L-BFGS (scipy) on the network's analytic gradient. Bounds asserted:
values agree with L-BFGS to 1e-9 (1 + |Psi|); after re-centring |grad V_d(0)| <= the
result's grad_tol (1e-9 max(1, L), L the Lipschitz bound of Psi) and, measured here,
<= 1e-12 on every random case.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import minimize

import es_impedance as es
from networks import softplus_bowl
from es_impedance.policy.activations import Activation
from es_impedance.exceptions import InvalidInputError, MinimumError, NotCenteredError
from es_impedance.policy.centering import export_weights, lipschitz_bound, psi_expression


# ---------------------------------------------------------------------- builders
def random_biased(dim, hidden, seed, activation=None, bias_scale=0.5) -> es.ICNNPotential:
    """Xavier weights with N(0, bias_scale^2) biases."""
    net = es.ICNNPotential(dim, hidden, bias=True, activation=activation, seed=seed)
    rng = np.random.default_rng(seed + 1000)
    theta = net.get_params()
    for b in net.layout.blocks:
        if b.name.startswith("b"):
            theta[b.offset : b.stop] = bias_scale * rng.normal(size=b.size)
    net.set_params(theta)
    return net


def set_block(net: es.ICNNPotential, theta: np.ndarray, name: str, value) -> None:
    b = net.layout[name]
    theta[b.offset : b.stop] = np.broadcast_to(np.asarray(value, dtype=float), b.shape).ravel()


def two_layer(dim, Wx0, b0, Wz1, Wx1, b1, activation=None) -> es.ICNNPotential:
    """Psi(x) = g(Wz1 g(Wx0 x + b0) + Wx1 x + b1), weights given explicitly."""
    Wx0 = np.atleast_2d(np.asarray(Wx0, dtype=float))
    net = es.ICNNPotential(dim, (Wx0.shape[0],), bias=True, activation=activation, seed=0)
    theta = net.get_params()
    for name, val in (("Wx0", Wx0), ("b0", b0), ("Wz1", Wz1), ("Wx1", Wx1), ("b1", b1)):
        set_block(net, theta, name, val)
    net.set_params(theta)
    return net


def lbfgs_min(net, seed, starts=6, scale=3.0) -> float:
    rng = np.random.default_rng(seed)
    f = lambda x: (float(net.value(x)), net.grad(x))  # noqa: E731
    best = np.inf
    for _ in range(starts):
        res = minimize(f, scale * rng.normal(size=net.dim), jac=True, method="L-BFGS-B",
                       options=dict(gtol=1e-12, ftol=1e-15, maxiter=3000))
        best = min(best, res.fun)
    return best


def random_biases_theta(pi: es.ESPolicy, seed: int, scale=0.5) -> np.ndarray:
    theta = pi.get_params()
    rng = np.random.default_rng(seed)
    base = pi.layout["potential"].offset
    for b in pi.potential_net.layout.blocks:
        if b.name.startswith("b"):
            theta[base + b.offset : base + b.stop] = scale * rng.normal(size=b.size)
    return theta


CASES = [(dim, hidden, seed) for dim in (1, 2, 3, 4) for hidden in ((8,), (16, 16), (8, 8, 8)) for seed in (0, 1)]


# ---------------------------------------------------------------------- against L-BFGS
@pytest.mark.parametrize("dim,hidden,seed", CASES)
def test_smooth_relu_minimum_matches_lbfgs(dim, hidden, seed):
    net = random_biased(dim, hidden, seed)
    res = es.locate_minimum(net)
    ref = lbfgs_min(net, seed)
    assert abs(res.value - ref) <= 1e-9 * (1.0 + abs(ref))
    _check_result(net, res)


@pytest.mark.parametrize("dim,hidden,seed", CASES)
def test_softplus_minimum_matches_lbfgs(dim, hidden, seed):
    net = softplus_bowl(dim, hidden, seed)
    res = es.locate_minimum(net)
    ref = lbfgs_min(net, seed)
    assert abs(res.value - ref) <= 1e-9 * (1.0 + abs(ref))
    _check_result(net, res)


def _check_result(net, res):
    assert isinstance(res, es.MinimumResult)
    assert res.x.dtype == np.float64 and res.x.shape == (net.dim,)
    assert res.value == float(net.value(res.x))
    g = np.linalg.norm(net.grad(res.x))
    assert g == res.grad_norm <= res.grad_tol
    assert res.grad_norm <= 1e-12
    assert res.grad_tol == pytest.approx(1e-9 * max(1.0, lipschitz_bound(net)))
    assert abs(res.objective - res.value) <= 1e-6 * (1.0 + abs(res.value))
    assert res.status in ("optimal", "optimal_inaccurate") and res.solver == "CLARABEL"
    assert np.linalg.norm(res.x) < res.radius
    assert res.gap_bound <= 1e-10


def test_repeated_solves_are_bit_identical():
    net = random_biased(3, (16, 16), 4)
    a, b = es.locate_minimum(net), es.locate_minimum(net)
    assert np.array_equal(a.x, b.x) and a.value == b.value


# ---------------------------------------------------------------------- non-unique / not attained
def test_min_norm_picks_the_minimiser_closest_to_the_goal():
    # Psi = g(g(w.x + c)) is exactly 0 on the half-space {w.x <= -c} (c > 0 keeps the goal
    # out of it); the minimiser closest to 0 is -c w / |w|^2.
    w, c = np.array([0.6, -0.8, 0.5]), 0.7
    net = two_layer(3, [w], [c], [[1.0]], [[0.0, 0.0, 0.0]], [0.0])
    res = es.locate_minimum(net)
    proj = -c * w / (w @ w)
    assert res.value <= 1e-18
    assert np.linalg.norm(res.x - proj) <= 1e-5
    # Any other minimiser is farther; solve 1 alone returns one of them.
    far = es.locate_minimum(net, min_norm=False)
    assert far.value <= 1e-12 and np.linalg.norm(far.x) >= np.linalg.norm(proj) - 1e-5
    assert res.min_norm_status in ("optimal", "optimal_inaccurate") and far.min_norm_status is None


def test_goal_is_kept_exactly_when_it_is_a_minimiser():
    net = es.ICNNPotential(2, (16, 16), bias=True, seed=3)  # zero biases: Psi(0) = min = 0
    res = es.locate_minimum(net)
    assert np.array_equal(res.x, np.zeros(2)) and res.value == 0.0


def test_softplus_infimum_at_infinity_raises():
    # Psi(x) = softplus(-x_1): decreases to 0 as x_1 -> infinity, never attained.
    net = two_layer(2, [[1.0, 0.0]], [0.0], [[-1.0]], [[-1.0, 0.0]], [0.0], activation=es.softplus())
    assert np.all(net.weights()[1]["Wz"] == 0.0)
    for kwargs in ({}, {"min_norm": False}, {"radius": 20.0}):
        with pytest.raises(MinimumError, match="not attained within radius"):
            es.locate_minimum(net, **kwargs)
    # Control: softplus(softplus(x) - x/2) = softplus(log(2 cosh(x/2))) attains its minimum at 0.
    bowl = two_layer(1, [[1.0]], [0.0], [[1.0]], [[-0.5]], [0.0], activation=es.softplus())
    res = es.locate_minimum(bowl)
    assert res.grad_norm <= res.grad_tol and abs(res.x[0]) <= 1e-12


def test_minimiser_outside_the_ball_raises_and_larger_radius_finds_it():
    # Psi = g(g(x_1 - 15) + g(15 - x_1)): zero exactly on the hyperplane x_1 = 15.
    net = two_layer(2, [[1.0, 0.0], [-1.0, 0.0]], [-15.0, 15.0], [[1.0, 1.0]], [[0.0, 0.0]], [0.0])
    with pytest.raises(MinimumError, match="not attained within radius 10"):
        es.locate_minimum(net)
    res = es.locate_minimum(net, radius=20.0)
    assert np.allclose(res.x, [15.0, 0.0], atol=1e-5) and res.value <= 1e-18


def test_inaccurate_answer_is_polished_or_refused():
    net = softplus_bowl(2, (16, 16), 0)
    sloppy = {"solver": "SCS", "solver_options": {"eps_abs": 1e-2, "eps_rel": 1e-2}}
    with pytest.raises(MinimumError, match="inaccurate"):
        es.locate_minimum(net, max_polish_steps=0, **sloppy)
    res = es.locate_minimum(net, **sloppy)
    exact = es.locate_minimum(net)
    assert res.solver == "SCS" and res.grad_norm <= res.grad_tol
    assert np.allclose(res.x, exact.x, atol=1e-9) and abs(res.value - exact.value) <= 1e-12


# ---------------------------------------------------------------------- DCP and clamping
def test_problem_is_dcp_after_clamping_tiny_negative_z_weights():
    net = random_biased(2, (8, 8), 5)
    theta = net.get_params()
    raw_layers = []
    for k in range(net.num_layers):
        if k > 0:
            b = net.layout[f"Wz{k}"]
            theta[b.offset] = -1e-12
    net.set_params(theta)
    for k in range(net.num_layers):
        raw_layers.append({
            "Wz": net.layout.view(net.params, f"Wz{k}").copy() if k else None,
            "Wx": net.layout.view(net.params, f"Wx{k}"),
            "b": net.layout.view(net.params, f"b{k}"),
        })
    x = cp.Variable(2)
    assert not psi_expression(x, raw_layers, net.activation, clamp=False).is_convex()
    clamped = psi_expression(x, raw_layers, net.activation)
    assert clamped.is_convex()
    assert cp.Problem(cp.Minimize(clamped), [cp.norm(x, 2) <= 10]).is_dcp()
    for lay in export_weights(net)[1:]:
        assert lay["Wz"].min() >= 0.0 and not np.any(np.signbit(lay["Wz"]))
    res = es.locate_minimum(net)
    assert res.grad_norm <= res.grad_tol


class _IdentityZ(es.ICNNPotential):
    """Fixture: z-weights used as they are (no ReLU), so they can be negative."""

    @staticmethod
    def z_weight_map(raw):
        return raw


def test_round_off_negative_effective_weights_are_clamped_material_ones_refused():
    net = _IdentityZ(2, (4,), bias=True, seed=0)
    theta = net.get_params()
    set_block(net, theta, "Wz1", [[1e-12 * -1, 0.5, 0.3, 0.2]])
    set_block(net, theta, "b0", [0.3, -0.2, 0.1, 0.4])
    net.set_params(theta)
    assert net.weights()[1]["Wz"][0, 0] == -1e-12
    exported = export_weights(net)[1]["Wz"]
    assert exported[0, 0] == 0.0 and not np.signbit(exported[0, 0])
    res = es.locate_minimum(net)
    assert res.grad_norm <= res.grad_tol
    set_block(net, theta, "Wz1", [[-0.5, 0.5, 0.3, 0.2]])
    net.set_params(theta)
    with pytest.raises(InvalidInputError, match=r"Wz1\[0, 0\].*not input-convex"):
        es.locate_minimum(net)


# ---------------------------------------------------------------------- arguments
def _cube_pos() -> Activation:
    return Activation(
        name="cube_pos", params={}, g=lambda y: np.maximum(y, 0.0) ** 3,
        dg=lambda y: 3 * np.maximum(y, 0.0) ** 2, d2g=lambda y: 6 * np.maximum(y, 0.0),
        torch_g=lambda y: y.clamp(min=0) ** 3, convex=True, nondecreasing=True,
        value_at_zero=0.0, slope_at_zero=0.0, slope_bound=None, curvature_bound=None,
    )


def test_unknown_activation_is_named():
    net = es.ICNNPotential(2, (4,), bias=True, activation=_cube_pos(), seed=0)
    with pytest.raises(InvalidInputError, match="cube_pos"):
        es.locate_minimum(net)
    with pytest.raises(InvalidInputError, match="cube_pos"):
        es.ESPolicy(2, (4,), (4,), icnn_bias=True, activation=_cube_pos())


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"radius": 0.0}, "radius"), ({"radius": np.nan}, "radius"), ({"radius": "big"}, "radius"),
        ({"level_tol": -1.0}, "level_tol"), ({"grad_tol": 0.0}, "grad_tol"),
        ({"max_polish_steps": -1}, "max_polish_steps"), ({"solver": "NO_SUCH"}, "not installed"),
        ({"solver": 3}, "solver"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        es.locate_minimum(random_biased(2, (4,), 0), **kwargs)


def test_wrong_object_and_incapable_solver():
    with pytest.raises(InvalidInputError, match="ESPolicy or an ICNNPotential"):
        es.locate_minimum(np.zeros(3))
    with pytest.raises(MinimumError, match="OSQP"):
        es.locate_minimum(random_biased(2, (4,), 0), solver="OSQP")


def test_solver_failure_names_the_status():
    with pytest.raises(MinimumError, match="CLARABEL returned status 'user_limit'"):
        es.locate_minimum(random_biased(2, (8, 8), 0), solver_options={"max_iter": 1})


def test_non_finite_weights_are_refused():
    net = random_biased(2, (4,), 0)
    net.params[3] = np.nan
    with pytest.raises(InvalidInputError, match="non-finite"):
        es.locate_minimum(net)


# ---------------------------------------------------------------------- re-centred policies
@pytest.mark.parametrize("dim,seed", [(1, 0), (2, 1), (3, 2), (4, 3)])
def test_recentred_policy_has_its_minimum_at_the_goal(dim, seed):
    pi = es.ESPolicy(dim, (16, 16), (8, 8), icnn_bias=True, seed=seed)
    pi.set_params(random_biases_theta(pi, seed))
    c = pi.centering
    assert c.status == "centred" and c.solver == "CLARABEL" and c.solver_status == "optimal"
    res = es.locate_minimum(pi)
    assert np.array_equal(c.offset, res.x)
    zero = np.zeros(dim)
    assert pi.potential(zero) == 0.0
    assert np.linalg.norm(pi.potential_grad(zero)) <= min(res.grad_tol, 1e-12)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(400, dim)) * np.logspace(-6, 1, 400)[:, None]
    assert np.all(pi.potential(x) > 0.0)
    assert np.allclose(pi.action(zero, zero), 0.0, atol=1e-12)
    # The un-centred potential would not have its minimum at the goal.
    raw = pi.potential_net
    assert np.linalg.norm(raw.grad(zero)) > 1e-3 or raw.value(zero) > raw.value(c.offset) + 1e-6


def test_manual_mode_refuses_to_act_until_recentred():
    pi = es.ESPolicy(2, (8, 8), (4,), icnn_bias=True, seed=0, recenter="manual")
    pi.set_params(random_biases_theta(pi, 1))
    x = np.array([0.1, -0.2])
    assert pi.centering.status == "pending"
    for call in (lambda: pi.action(x, x), lambda: pi.potential(x), lambda: pi.potential_grad(x),
                 lambda: pi.action_reference(x, x)):
        with pytest.raises(NotCenteredError):
            call()
    c = pi.recenter()
    assert c.status == "centred" and pi.potential(np.zeros(2)) == 0.0
    assert np.isfinite(pi.action(x, x)).all()
    pi.set_params(random_biases_theta(pi, 2))  # manual: new parameters -> pending again
    with pytest.raises(NotCenteredError):
        pi.action(x, x)


def test_auto_mode_relocates_on_set_params():
    pi = es.ESPolicy(2, (8, 8), (4,), icnn_bias=True, seed=0)
    offsets = []
    for s in (1, 2):
        pi.set_params(random_biases_theta(pi, s, scale=1.0))
        assert pi.centering.status == "centred"
        offsets.append(pi.centering.offset.copy())
        assert np.array_equal(offsets[-1], es.locate_minimum(pi.potential_net).x)
        assert pi.potential(np.zeros(2)) == 0.0
    assert not np.allclose(offsets[0], offsets[1])


def test_direct_mutation_of_potential_params_makes_centering_pending():
    pi = es.ESPolicy(2, (8, 8), (4,), icnn_bias=True, seed=0)
    pi.set_params(random_biases_theta(pi, 3))
    x = np.array([0.1, 0.3])
    pi.action(x, x)
    pi.potential_net.params[pi.potential_net.layout["b0"].offset] += 0.25
    assert pi.centering.status == "pending"
    with pytest.raises(NotCenteredError):
        pi.action(x, x)
    pi.recenter()
    assert pi.centering.status == "centred" and pi.potential(np.zeros(2)) == 0.0


def test_population_centering_equals_per_member_solves():
    pi = es.ESPolicy(3, (8, 8), (4,), icnn_bias=True, seed=0)
    thetas = np.stack([random_biases_theta(pi, s) for s in range(3)])
    offsets, values = pi.population_centering(thetas)
    for p in range(3):
        pi.set_params(thetas[p])
        res = es.locate_minimum(pi)
        assert np.array_equal(offsets[p], res.x) and values[p] == res.value
    assert not np.allclose(offsets[0], offsets[1])


def test_softplus_policy_is_centred():
    pi = es.ESPolicy(2, (16, 16), (4,), activation=es.softplus(), icnn_bias=True, seed=0,
                     recenter="manual")
    theta = pi.get_params()
    theta[: pi.potential_net.num_params] = softplus_bowl(2, (16, 16), 0).get_params()
    pi.set_params(theta)
    pi.recenter()
    zero = np.zeros(2)
    assert pi.potential(zero) == 0.0 and np.linalg.norm(pi.potential_grad(zero)) <= 1e-12
    x = np.random.default_rng(0).normal(size=(200, 2))
    assert np.all(pi.potential(x) > 0.0)
