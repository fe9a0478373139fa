"""NF-CEM baseline policy: hand-derived flow Jacobian, population evaluation, the
spring-damper (passivity) structure, parameters and files, what verify says about it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from es_impedance.exceptions import InvalidInputError
from es_impedance.learn.baselines import NFPolicy, run_cem


def _perturbed(dim, seed=0, scale=0.5, k=2.0):
    pol = NFPolicy(dim, stiffness=k, seed=seed)
    rng = np.random.default_rng(seed + 100)
    pol.set_params(pol.get_params() + scale * rng.standard_normal(pol.num_params))  # non-zero biases too
    return pol


def _torch_flow(pol, x):
    """Independent torch version of phi (from the documented flat layout)."""
    th = torch.tensor(pol.get_params())
    d, h = pol.dim, pol.flow.hidden
    y = x
    off = 0

    def take(*shape):
        nonlocal off
        n = int(np.prod(shape))
        out = th[off:off + n].reshape(shape)
        off += n
        return out

    base = torch.tensor((np.arange(d) % 2 == 0).astype(np.float64))
    for c in range(pol.flow.num_couplings):
        m = base if c % 2 == 0 else 1 - base
        W1s, b1s, W2s, b2s = take(h, d), take(h), take(d, h), take(d)
        W1t, b1t, W2t, b2t = take(h, d), take(h), take(d, h), take(d)
        z = y * m
        s = torch.tanh(W2s @ torch.tanh(W1s @ z + b1s) + b2s)
        t = W2t @ torch.tanh(W1t @ z + b1t) + b2t
        y = m * y + (1 - m) * (y * torch.exp(s) + t)
    assert off == pol.num_params
    return y


@pytest.mark.parametrize("dim", [2, 3])
def test_jacobian_matches_finite_differences(dim):
    pol = _perturbed(dim)
    x = np.random.default_rng(1).normal(scale=0.5, size=(7, dim))
    J = pol.flow_jacobian(x)
    h = 1e-6
    Jfd = np.stack([(pol.flow_map(x + h * e) - pol.flow_map(x - h * e)) / (2 * h) for e in np.eye(dim)], axis=-1)
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("dim", [2, 3])
def test_flow_and_jacobian_match_torch_autograd(dim):
    pol = _perturbed(dim, seed=3)
    x0 = np.random.default_rng(2).normal(size=dim)
    xt = torch.tensor(x0)
    J_t = torch.autograd.functional.jacobian(lambda z: _torch_flow(pol, z), xt).numpy()
    np.testing.assert_allclose(pol.flow_jacobian(x0), J_t, rtol=1e-10, atol=1e-12)
    phi0 = _torch_flow(pol, torch.zeros(dim)).numpy()
    np.testing.assert_allclose(pol.flow_map(x0), _torch_flow(pol, xt).numpy() - phi0, rtol=1e-12, atol=1e-12)


def test_population_equals_single():
    P, dim = 5, 2
    pols = [_perturbed(dim, seed=s) for s in range(P)]
    thetas = np.stack([p.get_params() for p in pols])
    rng = np.random.default_rng(4)
    x, v = rng.normal(size=(P, 3, dim)), rng.normal(size=(P, 3, dim))
    U = pols[0].population_action(thetas, x, v)
    V = pols[0].population_potential(thetas, x)
    for p, pol in enumerate(pols):
        np.testing.assert_allclose(U[p], pol.action(x[p], v[p]), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(V[p], pol.potential(x[p]), rtol=1e-12, atol=1e-14)
    assert U.shape == (P, 3, dim)
    off, val = pols[0].population_centering(thetas)
    assert off.shape == (P, dim) and not off.any() and not val.any()


@pytest.mark.parametrize("dim", [2, 3])
def test_spring_damper_structure(dim):
    """V(0) = 0, V >= 0, grad V = J^T K (phi - phi(0)) (finite differences of V),
    J^T D J symmetric positive definite, u = -grad V - D_x(x) v, and the power
    v.u = -v.grad V - v^T D_x v <= -v.grad V (passivity of the law)."""
    pol = _perturbed(dim, seed=5, scale=1.0, k=4.0)
    rng = np.random.default_rng(6)
    x, v = rng.normal(size=(50, dim)), rng.normal(size=(50, dim))
    assert abs(pol.potential(np.zeros(dim))) < 1e-14
    np.testing.assert_allclose(pol.action(np.zeros(dim), np.zeros(dim)), 0.0, atol=1e-14)
    assert (pol.potential(x) > 0).all()
    h = 1e-6
    gfd = np.stack([(pol.potential(x + h * e) - pol.potential(x - h * e)) / (2 * h) for e in np.eye(dim)], axis=-1)
    g = pol.potential_grad(x)
    np.testing.assert_allclose(g, gfd, rtol=1e-5, atol=1e-7)
    D = pol.damping_at(x)
    np.testing.assert_allclose(D, np.swapaxes(D, -1, -2), atol=1e-14)
    assert np.linalg.eigvalsh(D).min() > 0
    u = pol.action(x, v)
    np.testing.assert_allclose(u, -g - np.einsum("bij,bj->bi", D, v), rtol=1e-10, atol=1e-12)
    dissipated = np.einsum("bi,bi->b", v, u) + np.einsum("bi,bi->b", v, g)
    assert (dissipated < 0).all()
    # the damping depends on the position: the same velocity at two points gets two matrices
    assert not np.allclose(pol.damping_at(x[0]), pol.damping_at(x[1]))


def test_flat_params_round_trip_and_file(tmp_path):
    pol = _perturbed(3, seed=7, k=4.0)
    theta = pol.get_params()
    other = NFPolicy(3, stiffness=4.0, seed=99)
    assert not np.array_equal(other.get_params(), theta)
    other.set_params(theta)
    np.testing.assert_array_equal(other.get_params(), theta)
    x = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(other.action(x, x), pol.action(x, x))
    pol.save(tmp_path / "nf.safetensors")
    back = NFPolicy.load(tmp_path / "nf.safetensors")
    assert back.config() == pol.config()
    np.testing.assert_array_equal(back.get_params(), theta)
    assert NFPolicy(2).num_params == 656 and NFPolicy(3).num_params == 920


def test_invalid_inputs_raise():
    pol = NFPolicy(2)
    with pytest.raises(InvalidInputError, match="theta"):
        pol.set_params(np.zeros(3))
    with pytest.raises(InvalidInputError, match="x"):
        pol.action(np.zeros(3), np.zeros(3))
    with pytest.raises(InvalidInputError, match="stiffness"):
        NFPolicy(2, stiffness=0.0)
    with pytest.raises(InvalidInputError, match="dim"):
        NFPolicy(1)
    with pytest.raises(InvalidInputError, match="x"):
        pol.action(np.array([np.nan, 0.0]), np.zeros(2))
    with pytest.raises(InvalidInputError, match="offsets"):
        pol.population_action(pol.get_params()[None], np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 2)))


def test_verify_findings():
    """verify.certify on an NF policy: the minimum is at the goal, but the law does not
    have verify's structure u = -grad V - D(v) v with D a function of v (NF's damping
    depends on x), and V is not convex in general. (J^T D J is positive definite in exact
    arithmetic -- test_spring_damper_structure -- but has no eigenvalue floor: at the
    large states verify probes it is numerically singular, so that check is not asserted.)"""
    import verify

    pol = _perturbed(2, seed=0, scale=1.0)
    cert = verify.certify(pol, seed=0, budget="quick",
                          checks=("convexity", "minimum_at_goal", "action_structure"))
    assert cert.checks["minimum_at_goal"].passed
    assert not cert.checks["action_structure"].passed
    assert not cert.checks["convexity"].passed
    assert not cert.ok


def test_nf_cem_smoke_run(tmp_path):
    run = run_cem("block2d", NFPolicy(2, stiffness=2.0, seed=0), seed=0, iterations=3, init_std=0.15, out=tmp_path,
                  record_iterations=(0, -1))
    assert len(run.rows) == 3 and all(np.isfinite(r["mean_return"]) for r in run.rows)
    assert run.rows[-1]["best_return"] >= run.rows[0]["max_return"]
    assert (tmp_path / "final.safetensors").exists() and (tmp_path / "traj_0.npy").exists()
    back = NFPolicy.load(tmp_path / "final.safetensors")
    np.testing.assert_array_equal(back.get_params(), run.final_params)
