"""Activations: values, derivatives against finite differences and torch, and the
declared facts (convexity, monotonicity, value/slope at zero, bounds)."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.policy.activations import activation_from_config

import broken_policies as bp

ACTS = [es.smooth_relu(0.01), es.smooth_relu(0.5), es.softplus()]
reals = st.floats(-50, 50, allow_nan=False)


@pytest.mark.parametrize("act", ACTS, ids=lambda a: f"{a.name}{a.params}")
def test_derivatives_match_finite_differences(act):
    y = np.linspace(-3, 3, 2001)
    y = y[np.abs(y - act.params.get("smoothing", 99)) > 1e-4]
    y = y[np.abs(y) > 1e-4]  # kinks of g'' for the smooth ReLU
    h = 1e-6
    fd1 = (act.g(y + h) - act.g(y - h)) / (2 * h)
    fd2 = (act.dg(y + h) - act.dg(y - h)) / (2 * h)
    assert np.allclose(act.dg(y), fd1, atol=1e-6)
    assert np.allclose(act.d2g(y), fd2, atol=1e-4)


@pytest.mark.parametrize("act", ACTS, ids=lambda a: f"{a.name}{a.params}")
def test_torch_value_matches_numpy(act):
    y = np.linspace(-5, 5, 101)
    assert np.allclose(act.torch_g(torch.tensor(y)).numpy(), act.g(y), atol=1e-14)


@pytest.mark.parametrize("act", ACTS, ids=lambda a: f"{a.name}{a.params}")
@given(a=reals, b=reals, t=st.floats(0, 1))
def test_declared_convex_and_nondecreasing_hold(act, a, b, t):
    assert act.convex and act.nondecreasing
    m = t * a + (1 - t) * b
    assert act.g(m) <= t * act.g(a) + (1 - t) * act.g(b) + 1e-12
    lo, hi = min(a, b), max(a, b)
    assert act.g(lo) <= act.g(hi) + 1e-15
    assert 0.0 <= act.dg(a) <= act.slope_bound
    assert 0.0 <= act.d2g(a) <= act.curvature_bound + 1e-12


@pytest.mark.parametrize("act", ACTS, ids=lambda a: f"{a.name}{a.params}")
def test_declared_values_at_zero(act):
    assert act.g(0.0) == pytest.approx(act.value_at_zero, abs=1e-15)
    assert act.dg(0.0) == pytest.approx(act.slope_at_zero, abs=1e-15)


def test_smooth_relu_pieces():
    g = es.smooth_relu(0.01)
    assert g.zero_at_zero
    assert g.g(-1.0) == 0.0
    assert g.g(0.005) == pytest.approx(0.005**2 / 0.02)
    assert g.g(2.0) == pytest.approx(2.0 - 0.005)
    assert not es.softplus().zero_at_zero
    assert es.softplus().g(0.0) == pytest.approx(math.log(2))


def test_softplus_is_stable_for_large_inputs():
    sp = es.softplus()
    assert np.isfinite(sp.g(np.array([-1e4, 1e4]))).all()
    assert sp.g(1e4) == pytest.approx(1e4)


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf"), "x"])
def test_smoothing_must_be_positive(bad):
    with pytest.raises(ValueError, match="smoothing"):
        es.smooth_relu(bad)


def test_config_round_trip_and_unknown_name():
    for act in ACTS:
        back = activation_from_config(act.to_config())
        assert back.name == act.name and back.params == act.params
    with pytest.raises(ValueError, match="unknown name 'square'"):
        activation_from_config({"name": "square"})


# ----------------------------------------------------------------------------- facts owned by the activation
def test_activations_own_their_facts_and_an_unknown_kernel_id_raises():
    for act in (es.smooth_relu(0.05), es.softplus()):
        assert act.c1 is True and act.builtin and act.dcp is not None
    relu = bp.relu_activation()
    assert relu.c1 is False and not relu.builtin and relu.dcp is None
    with pytest.raises(es.InvalidInputError, match="kernel: 'no_such_kernel' is not a registered activation"):
        dataclasses.replace(es.softplus(), kernel="no_such_kernel")  # an integer code 7 was silently run as softplus
    for bad in (7, True, 0):
        with pytest.raises(es.InvalidInputError, match="kernel"):
            dataclasses.replace(es.softplus(), kernel=bad)
    # a modified declaration is no longer the built-in (its facts are only checked behaviourally)
    assert not dataclasses.replace(es.softplus(), curvature_bound=0.5).builtin


def test_locate_minimum_uses_the_activations_own_dcp_form():
    import cvxpy as cp

    from es_impedance.policy.centering import psi_expression

    pi = es.ESPolicy(2, (6,), (4,), icnn_bias=True, seed=2)
    net = pi.potential_net
    x = np.array([0.3, -0.2])
    expr = psi_expression(cp.Constant(x), net.weights(), net.activation)
    assert expr.value == pytest.approx(float(net.evaluate(net.params, x, order=0)[0]), rel=1e-9)
    with pytest.raises(es.InvalidInputError, match="Activation.dcp is None"):
        psi_expression(cp.Constant(x), net.weights(), bp.relu_activation())
