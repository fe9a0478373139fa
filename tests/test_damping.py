"""DampingNetwork: D = L L^T + d_min I is symmetric with lambda_min >= d_min for every
v and every parameter value; layout, counts and bad settings."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.policy.torch_reference import TorchESPolicy


@given(dim=st.integers(1, 5), seed=st.integers(0, 2**16),
       scale=st.sampled_from([1e-3, 1.0, 30.0]), vmag=st.sampled_from([0.0, 1e-3, 1.0, 1e3, 1e6]))
def test_positive_definite_for_any_parameters(dim, seed, scale, vmag):
    rng = np.random.default_rng(seed)
    net = es.DampingNetwork(dim, (6, 5), eps=1e-3, d_min=0.05, seed=seed)
    net.set_params(rng.normal(scale=scale, size=net.num_params))
    v = rng.normal(size=(20, dim)) * vmag
    D = net.matrix(v)
    assert np.allclose(D, np.swapaxes(D, -1, -2), rtol=0, atol=0)
    lam = np.linalg.eigvalsh(D)
    assert (lam >= 0.05 * (1 - 1e-9)).all()


def test_cholesky_factor_structure():
    net = es.DampingNetwork(4, (8,), seed=2)
    L = net.cholesky_factor(net.params, np.random.default_rng(0).normal(size=(1, 10, 4)))
    assert np.all(np.triu(L, 1) == 0)
    assert (np.diagonal(L, axis1=-2, axis2=-1) >= net.eps).all()


def test_damping_at_rest_is_strictly_positive():
    """The authors' quirk (diagonal times v) gives D(0) = 0; ours does not."""
    net = es.DampingNetwork(3, (12, 12), seed=0)
    assert np.linalg.eigvalsh(net.matrix(np.zeros(3))).min() >= net.d_min


def test_matches_torch_reference():
    pi = es.ESPolicy(3, (4,), (7, 7), seed=4)
    pi.set_params(pi.get_params() + np.random.default_rng(1).normal(size=pi.num_params))
    v = np.random.default_rng(2).normal(size=(9, 3))
    Dt = TorchESPolicy(pi).damping(torch.tensor(v)).detach().numpy()
    assert np.allclose(pi.damping(v), Dt, atol=1e-13)


def test_counts_and_dim_one():
    assert es.DampingNetwork(2, (8, 8)).num_params == 114 + 105
    assert es.DampingNetwork(3, (12, 12)).num_params == 243 + 243
    one = es.DampingNetwork(1, (3,))
    assert one.nets == ["diag"] and one.matrix(np.array([0.7])).shape == (1, 1)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"eps": 0.0}, "eps"), ({"eps": -1.0}, "eps"), ({"d_min": 0.0}, "d_min"),
     ({"d_min": float("nan")}, "d_min"), ({"hidden": (0,)}, "damping_hidden"), ({"dim": -1}, "dim")],
)
def test_invalid_settings(kwargs, match):
    args = {"dim": 2, "hidden": (4,)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        es.DampingNetwork(**args)


def test_bad_velocity():
    net = es.DampingNetwork(2, (4,))
    with pytest.raises(ValueError, match="v: expected shape"):
        net.matrix(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="v: expected finite"):
        net.matrix([np.inf, 0.0])
