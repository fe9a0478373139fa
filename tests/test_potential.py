"""ICNNPotential: analytic gradient and Hessian against torch autograd, convexity by
construction, Psi(0) = 0 without biases, parameter layout and counts."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.policy.torch_reference import TorchESPolicy


def torch_psi(pot, x):
    """Independent autograd reference of Psi built from the raw layout."""
    pi = es.ESPolicy(pot.dim, pot.hidden, (4,), icnn_bias=pot.bias, activation=pot.activation, recenter="manual")
    pi.potential_net.set_params(pot.params)
    return TorchESPolicy(pi).psi(x)


sizes = st.tuples(st.integers(1, 4), st.lists(st.integers(1, 9), min_size=1, max_size=3))


@given(sz=sizes, seed=st.integers(0, 2**16), scale=st.sampled_from([0.1, 1.0, 5.0]),
       act=st.sampled_from(["smooth_relu", "softplus"]), bias=st.booleans())
def test_grad_and_hessian_match_autograd(sz, seed, scale, act, bias):
    dim, hidden = sz
    activation = es.smooth_relu(0.3) if act == "smooth_relu" else es.softplus()
    pot = es.ICNNPotential(dim, hidden, bias=bias, activation=activation, seed=seed)
    rng = np.random.default_rng(seed)
    pot.set_params(pot.get_params() * scale + rng.normal(scale=0.1, size=pot.num_params) * bias)
    x = rng.normal(size=(5, dim))
    val, grad, hess = pot.evaluate(pot.params, x, order=2)
    xt = torch.tensor(x, requires_grad=True)
    vt = torch_psi(pot, xt)
    (gt,) = torch.autograd.grad(vt.sum(), xt)
    assert np.allclose(val, vt.detach().numpy(), rtol=1e-12, atol=1e-12)
    assert np.allclose(grad, gt.numpy(), rtol=1e-10, atol=1e-12)
    for i in range(len(x)):
        Ht = torch.autograd.functional.hessian(lambda z: torch_psi(pot, z), torch.tensor(x[i]))
        assert np.allclose(hess[i], Ht.numpy(), rtol=1e-9, atol=1e-10)


@given(seed=st.integers(0, 2**16), dim=st.integers(1, 4))
def test_hessian_is_psd_and_potential_convex(seed, dim):
    pot = es.ICNNPotential(dim, (8, 8), bias=True, seed=seed)
    rng = np.random.default_rng(seed)
    pot.set_params(pot.get_params() * 3 + rng.normal(size=pot.num_params))
    x = rng.normal(size=(50, dim))
    assert np.linalg.eigvalsh(pot.hessian(x)).min() >= -1e-10
    a, b = rng.normal(size=(2, 200, dim))
    assert (pot.value((a + b) / 2) <= (pot.value(a) + pot.value(b)) / 2 + 1e-10).all()


def test_negative_raw_z_weights_are_clamped():
    pot = es.ICNNPotential(2, (6, 6), seed=1)
    theta = pot.get_params()
    theta[pot.layout["Wz1"].offset : pot.layout["Wz1"].stop] = -1.0
    pot.set_params(theta)
    assert all((W >= 0).all() for W in pot.effective_z_weights())
    assert np.all(pot.effective_z_weights()[0] == 0.0)


def test_zero_bias_smooth_relu_is_zero_at_goal():
    pot = es.ICNNPotential(3, (24, 24), seed=5)
    assert not pot.needs_centering
    assert pot.value(np.zeros(3)) == 0.0
    assert np.all(pot.grad(np.zeros(3)) == 0.0)
    assert (pot.value(np.random.default_rng(0).normal(size=(100, 3))) >= 0).all()


def test_bias_or_softplus_needs_centering():
    assert es.ICNNPotential(2, (4,), bias=True).needs_centering
    assert es.ICNNPotential(2, (4,), activation=es.softplus()).needs_centering


def test_parameter_counts_and_layout():
    pot = es.ICNNPotential(2, (16, 16))
    assert pot.num_params == 2 * 16 + (16 * 16 + 16 * 2) + (16 + 2)
    names = [b.name for b in pot.layout.blocks]
    assert names == ["Wx0", "Wz1", "Wx1", "Wz2", "Wx2"]
    assert es.ICNNPotential(2, (16, 16), bias=True).num_params == pot.num_params + 33


def test_initialisation_is_seeded():
    a = es.ICNNPotential(3, (5,), seed=7).get_params()
    b = es.ICNNPotential(3, (5,), seed=7).get_params()
    c = es.ICNNPotential(3, (5,), seed=8).get_params()
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_population_evaluation_matches_single():
    pot = es.ICNNPotential(3, (7, 5), bias=True, seed=0)
    rng = np.random.default_rng(0)
    thetas = rng.normal(size=(4, pot.num_params))
    x = rng.normal(size=(4, 6, 3))
    vals, grads, hess = pot.evaluate(thetas, x, order=2)
    for p in range(4):
        v1, g1, h1 = pot.evaluate(thetas[p], x[p], order=2)
        assert np.allclose(vals[p], v1) and np.allclose(grads[p], g1) and np.allclose(hess[p], h1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dim": 0}, "dim"),
        ({"dim": 2.5}, "dim"),
        ({"hidden": ()}, "icnn_hidden"),
        ({"hidden": (4, 0)}, r"icnn_hidden\[1\]"),
        ({"smoothing": 0.0}, "smoothing"),
        ({"smoothing": -1.0}, "smoothing"),
    ],
)
def test_invalid_settings(kwargs, match):
    args = {"dim": 2, "hidden": (4,)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        es.ICNNPotential(**args)


def test_non_monotone_activation_is_refused():
    sq = es.Activation(
        name="square", params={}, g=lambda y: y * y, dg=lambda y: 2 * y, d2g=lambda y: 2 + 0 * y,
        torch_g=lambda y: y * y, convex=True, nondecreasing=False, value_at_zero=0.0,
        slope_at_zero=0.0, slope_bound=None, curvature_bound=2.0,
    )
    with pytest.raises(ValueError, match="nondecreasing=False"):
        es.ICNNPotential(2, (4,), activation=sq)


def test_bad_states():
    pot = es.ICNNPotential(3, (4,))
    with pytest.raises(ValueError, match=r"x: expected shape \(\.\.\., 3\), got shape \(2,\)"):
        pot.value(np.zeros(2))
    with pytest.raises(ValueError, match="x: expected finite"):
        pot.grad(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="theta: expected shape"):
        pot.set_params(np.zeros(3))
