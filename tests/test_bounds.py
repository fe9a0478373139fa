"""Certified bounds: sound (never exceeded by sampled values, for any parameters) and
not vacuous (ratio to the sampled extreme reported and moderate on paper-size policies)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from verify.bounds import certified_bounds, damping_bounds, potential_bounds, sampled_extremes


def random_policy(dim, hidden, dhidden, seed, scale, smoothing=0.01):
    pi = es.ESPolicy(dim, hidden, dhidden, seed=seed, smoothing=smoothing)
    rng = np.random.default_rng(seed)
    pi.set_params(pi.get_params() * scale + rng.normal(scale=0.5 * scale, size=pi.num_params))
    return pi


@given(dim=st.integers(1, 4), hidden=st.lists(st.integers(1, 10), min_size=1, max_size=3),
       dhidden=st.lists(st.integers(1, 10), min_size=1, max_size=2), seed=st.integers(0, 9999),
       scale=st.sampled_from([1e-2, 1.0, 10.0]), smoothing=st.sampled_from([0.01, 0.3]))
def test_bounds_are_sound(dim, hidden, dhidden, seed, scale, smoothing):
    pi = random_policy(dim, hidden, dhidden, seed, scale, smoothing)
    b = certified_bounds(pi)
    s = sampled_extremes(pi, n=1000, seed=seed, scales=(1e-3 / scale, 1e-2, 1e-1, 1.0, 10.0))
    slack = 1 + 1e-9
    assert s["stiffness_max"] <= b.stiffness_max * slack
    # eigvalsh is accurate to ~1e-16 of the matrix norm: allow that much round-off
    assert s["stiffness_min"] >= b.stiffness_min / slack - 1e-13 * s["stiffness_max"]
    assert s["potential_force_max"] <= b.potential_force_max * slack
    assert s["damping_min"] >= b.damping_min / slack - 1e-13 * s["damping_max"]
    assert s["damping_max"] <= b.damping_max * slack


def test_curvature_bound_is_attained_order_of_magnitude_in_one_dimension():
    """dim 1, one hidden unit: Psi = g(w2 g(w1 x)); the kink band is found densely."""
    pi = es.ESPolicy(1, (1,), (2,), seed=0)
    theta = pi.get_params()
    theta[:3] = [2.0, 1.5, 0.0]  # Wx0, Wz1, Wx1
    pi.set_params(theta)
    x = np.linspace(-1, 1, 200001)[:, None]
    sampled = np.linalg.eigvalsh(pi.potential_hessian(x)).max()
    bound = certified_bounds(pi).stiffness_max
    assert sampled <= bound * (1 + 1e-12)
    assert bound / sampled < 3.0


def test_damping_bounds_tight_for_constant_network():
    """Zero input weights make D constant; the interval bounds are then exact."""
    net = es.DampingNetwork(2, (3,), eps=0.1, d_min=0.01, seed=0)
    theta = np.zeros(net.num_params)
    net.set_params(theta)
    lo, hi = damping_bounds(net)
    D = net.matrix(np.zeros(2))
    eig = np.linalg.eigvalsh(D)
    assert lo == pytest.approx(eig.min(), rel=1e-12) and hi == pytest.approx(eig.max(), rel=1e-12)


def test_bounds_not_vacuous_on_paper_sizes():
    ratios = []
    for seed in range(3):
        pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
        b = certified_bounds(pi).to_dict()
        s = sampled_extremes(pi, n=4000, seed=seed)
        ratios.append({k: b[k] / s[k] for k in ("stiffness_max", "potential_force_max", "damping_max")})
    for r in ratios:
        assert all(np.isfinite(v) and 1.0 <= v < 50.0 for v in r.values()), r


def test_strong_convexity_floor_is_min_stiffness():
    pi = es.ESPolicy(2, (4,), (3,), eta_init=[0.2, 3.0])
    assert certified_bounds(pi).stiffness_min == pytest.approx(0.2)


def test_unbounded_activation_gives_infinite_bounds():
    sq = es.Activation(
        name="square", params={}, g=lambda y: y * y, dg=lambda y: 2 * y, d2g=lambda y: 2 + 0 * y,
        torch_g=lambda y: y * y, convex=True, nondecreasing=False, value_at_zero=0.0,
        slope_at_zero=0.0, slope_bound=None, curvature_bound=2.0,
    )
    pot = es.ICNNPotential(2, (3,), activation=sq, check_activation=False)
    kmax, _, fmax = potential_bounds(pot, np.ones(2))
    assert kmax == float("inf") and fmax == float("inf")
