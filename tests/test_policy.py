"""ESPolicy: the API contract, the compiled fast path against the numpy and torch
references, the population API, parameter layout/counts and bad input."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import es_impedance as es
from es_impedance.policy import kernel
from es_impedance.policy.activations import activation_kernel, builtin_names, registered
from es_impedance.policy.es_policy import shaped_potential
from es_impedance.policy.specialise import specialise
from es_impedance.policy.torch_reference import TorchESPolicy
from networks import softplus_policy

rng0 = np.random.default_rng(0)


def perturbed(pi, scale=0.5, seed=0):
    pi.set_params(pi.get_params() + scale * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def test_paper_parameter_counts():
    assert es.ESPolicy(2, (16, 16), (8, 8)).num_params == 559  # block task
    assert es.ESPolicy(3, (24, 24), (12, 12)).num_params == 1236  # peg task


def test_action_is_minus_grad_minus_damping():
    pi = perturbed(es.ESPolicy(3, (24, 24), (12, 12)))
    x, v = rng0.normal(size=(2, 10, 3))
    expected = -pi.potential_grad(x) - np.einsum("...ij,...j->...i", pi.damping(v), v)
    assert np.allclose(pi.action(x, v), expected, atol=1e-12)
    S = pi.stiffness
    assert np.allclose(pi.potential(x) - pi.potential_net.value(x), 0.5 * (S * x * x).sum(-1))


@given(dim=st.integers(1, 4), h=st.lists(st.integers(1, 8), min_size=1, max_size=3),
       dh=st.lists(st.integers(1, 8), min_size=1, max_size=2), seed=st.integers(0, 999),
       scale=st.sampled_from([0.0, 0.3, 3.0]), act=st.sampled_from(["smooth_relu", "smooth_relu_wide"]))
def test_fast_path_matches_numpy_and_torch(dim, h, dh, seed, scale, act):
    activation = es.smooth_relu(0.01 if act == "smooth_relu" else 0.7)
    pi = perturbed(es.ESPolicy(dim, h, dh, seed=seed, activation=activation), scale, seed)
    assert pi.uses_kernel
    rng = np.random.default_rng(seed)
    x, v = rng.normal(size=(2, 6, dim))
    fast = pi.action(x, v)
    assert np.allclose(fast, pi.action_reference(x, v), rtol=1e-12, atol=1e-12)
    assert np.allclose(pi.action(x[0], v[0]), fast[0], rtol=1e-13, atol=1e-13)
    ut = TorchESPolicy(pi).action(torch.tensor(x), torch.tensor(v)).detach().numpy()
    assert np.allclose(fast, ut, rtol=1e-10, atol=1e-12)


def builtin_compiled_policies():
    """One policy per built-in activation with a compiled twin (the smooth ReLU with biases
    and a re-centring, softplus re-centred), perturbed."""
    sr = perturbed(es.ESPolicy(3, (8, 8), (4,), icnn_bias=True, seed=4), 0.3, 4)
    return {"smooth_relu": sr, "softplus": softplus_policy(3, seed=1, hidden=(6, 6))}


def test_every_builtin_compiled_activation_matches_the_numpy_twins():
    """The compiled action against its numpy twin ESPolicy.action_reference (never against
    itself), and the compiled V_d (kernel.shaped_potential) against the numpy
    shaped_potential of ESPolicy.potential, for every built-in activation the registry
    gives a compiled twin."""
    pols = builtin_compiled_policies()
    assert set(pols) == {n for n in builtin_names() if registered(n).kernel is not None}
    rng = np.random.default_rng(7)
    for name, pi in pols.items():
        assert pi.uses_kernel and pi.potential_net.activation.kernel == name
        assert pi.compiled(kernel.action_single) is specialise(kernel.action_single, activation_kernel(name))
        x, v = rng.normal(scale=0.3, size=(2, 40, 3))
        assert np.allclose(pi.action(x, v), pi.action_reference(x, v), rtol=1e-12, atol=1e-13), name
        assert np.allclose(pi.action(x[0], v[0]), pi.action_reference(x[0], v[0]), rtol=1e-12, atol=1e-13), name
        thetas = np.stack([pi.get_params()] * 2)
        off, val = pi.population_centering(thetas)
        assert np.allclose(pi.population_action(thetas, x[:2], v[:2], off),
                           pi.population_action_reference(thetas, x[:2], v[:2], off), rtol=1e-12, atol=1e-13)
        theta, ints, floats = pi.kernel_tables
        c = pi.centering
        vd = pi.compiled(kernel.shaped_potential)
        compiled_V = np.array([vd(theta, ints, floats, c.offset, c.value, xi) for xi in x])
        assert np.allclose(compiled_V, pi.potential(x), rtol=1e-12, atol=1e-14), name
        assert np.allclose(pi.population_potential(thetas, x[:2], off, val), pi.potential(x[:2]), rtol=1e-13, atol=1e-15)
        assert np.isnan(vd(theta, ints, floats, c.offset, c.value, np.array([np.nan, 0.0, 0.0])))
        # the registered compiled twin equals the activation's numpy functions
        act, k = pi.potential_net.activation, activation_kernel(name)
        cst = k.constant_for(act.params)
        y = np.concatenate([np.linspace(-4, 4, 801), [-1e3, -30.0, 0.0, 1e-9, 30.0, 1e3]])
        for compiled_fn, numpy_fn in ((k.value, act.g), (k.slope, act.dg), (k.curvature, act.d2g)):
            assert np.allclose([compiled_fn(float(a), cst) for a in y], numpy_fn(y), rtol=1e-13, atol=1e-300), name


def test_shaped_potential_is_the_one_formula_of_every_path():
    """V_d = 1/2 x^T S x + (Psi(x + x*) - Psi(x*)): potential, population_potential and the
    torch reference give it (the population and torch paths call the same function)."""
    pi = builtin_compiled_policies()["softplus"]
    x = np.random.default_rng(8).normal(scale=0.3, size=(5, 3))
    c = pi.centering
    psi = pi.potential_net.evaluate(pi.potential_net.params, x + c.offset, order=0)[0]
    assert np.array_equal(pi.potential(x), shaped_potential(pi.stiffness, x, psi, c.value))
    tp = TorchESPolicy(pi).potential(torch.tensor(x)).detach().numpy()
    assert np.allclose(tp, pi.potential(x), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_uses_the_centring_offset(seed):
    pi = es.ESPolicy(3, (8, 8), (4,), icnn_bias=True, seed=seed)
    theta = pi.get_params()
    rng = np.random.default_rng(seed)
    pot = pi.layout["potential"]
    theta[pot.offset : pot.stop] += rng.normal(scale=1.0, size=pot.size)
    pi.set_params(theta)  # auto mode: re-centred by the convex solve
    assert pi.centering.status == "centred"
    x, v = rng.normal(size=(2, 5, 3))
    assert np.allclose(pi.action(x, v), pi.action_reference(x, v), atol=1e-12)
    assert np.allclose(pi.action(x[0], v[0]), pi.action_reference(x[0], v[0]), atol=1e-12)
    assert np.abs(pi.action(np.zeros(3), np.zeros(3))).max() < 1e-9
    thetas = np.stack([theta, theta])
    offsets, values = pi.population_centering(thetas)
    assert np.allclose(pi.population_action(thetas, x[:2], v[:2], offsets), pi.action(x[:2], v[:2]), atol=1e-12)


def test_manual_recenter_mode_refuses_to_act():
    pi = es.ESPolicy(2, (5, 5), (4,), icnn_bias=True, recenter="manual")
    for call in (lambda: pi.action(np.zeros(2), np.zeros(2)), lambda: pi.potential(np.zeros(2)),
                 lambda: pi.potential_grad(np.zeros(2))):
        with pytest.raises(es.NotCenteredError):
            call()
    pi.recenter()
    assert pi.centering.ready


def test_broadcasting_and_shapes():
    pi = es.ESPolicy(2, (4,), (4,))
    assert pi.action(np.zeros(2), np.zeros(2)).shape == (2,)
    assert pi.action(np.zeros((5, 2)), np.zeros(2)).shape == (5, 2)
    assert pi.action(np.zeros((3, 1, 2)), np.zeros((4, 2))).shape == (3, 4, 2)
    assert pi.potential(np.zeros((3, 4, 2))).shape == (3, 4)
    assert pi.potential_hessian(np.zeros((3, 2))).shape == (3, 2, 2)
    assert pi.damping(np.zeros((7, 2))).shape == (7, 2, 2)


def test_goal_is_equilibrium_and_minimum():
    pi = perturbed(es.ESPolicy(3, (24, 24), (12, 12)))
    assert np.all(pi.action(np.zeros(3), np.zeros(3)) == 0.0)
    assert pi.potential(np.zeros(3)) == 0.0
    assert (pi.potential(rng0.normal(size=(100, 3))) > 0).all()


def test_get_set_params_round_trip_and_copy_semantics():
    pi = es.ESPolicy(2, (4,), (3,))
    theta = pi.get_params()
    theta[:] = 0.25
    assert not np.array_equal(pi.get_params(), theta)  # get_params returns a copy
    pi.set_params(theta)
    assert np.array_equal(pi.get_params(), theta)
    assert np.allclose(pi.stiffness, 0.25)


def test_stiffness_is_clamped():
    pi = es.ESPolicy(3, (4,), (3,), eta_bounds=(1e-3, 5.0))
    theta = pi.get_params()
    e = pi.layout["eta"]
    theta[e.offset : e.stop] = [-10.0, 2.0, 100.0]
    pi.set_params(theta)
    assert np.array_equal(pi.stiffness, [1e-3, 2.0, 5.0])
    assert np.array_equal(pi.eta, [-10.0, 2.0, 100.0])


def test_parameter_table_covers_the_vector():
    pi = es.ESPolicy(3, (24, 24), (12, 12))
    table = pi.parameter_table()
    assert table[0]["start"] == 0 and table[-1]["stop"] == pi.num_params
    assert all(a["stop"] == b["start"] for a, b in zip(table, table[1:]))


def test_population_matches_individual_policies():
    pi = es.ESPolicy(3, (24, 24), (12, 12))
    P = 15
    thetas = pi.get_params() + 0.3 * rng0.normal(size=(P, pi.num_params))
    x, v = rng0.normal(size=(2, P, 4, 3))
    pop = pi.population_action(thetas, x, v)
    ref = pi.population_action_reference(thetas, x, v)
    assert np.allclose(pop, ref, atol=1e-12)
    Vs = pi.population_potential(thetas, x)
    for p in range(P):
        q = es.ESPolicy(3, (24, 24), (12, 12))
        q.set_params(thetas[p])
        assert np.allclose(pop[p], q.action(x[p], v[p]), atol=1e-13)
        assert np.allclose(Vs[p], q.potential(x[p]), atol=1e-13)
    assert pi.population_action(thetas, x[:, 0], v[:, 0]).shape == (P, 3)


def test_population_bad_input():
    pi = es.ESPolicy(2, (4,), (3,))
    thetas = np.tile(pi.get_params(), (3, 1))
    with pytest.raises(ValueError, match=r"thetas: expected shape \(P, "):
        pi.population_action(thetas[:, :-1], np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"x: expected shape \(3, \.\.\., 2\)"):
        pi.population_action(thetas, np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="v: expected shape"):
        pi.population_action(thetas, np.zeros((3, 2)), np.zeros((3, 1, 2)))
    bad = thetas.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="thetas: expected finite"):
        pi.population_action(bad, np.zeros((3, 2)), np.zeros((3, 2)))


@pytest.mark.parametrize("which", ["x", "v"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_states_raise_naming_the_argument(which, bad):
    pi = es.ESPolicy(3, (4,), (3,))
    x, v = np.zeros(3), np.zeros(3)
    (x if which == "x" else v)[1] = bad
    with pytest.raises(ValueError, match=f"{which}: expected finite"):
        pi.action(x, v)
    with pytest.raises(ValueError, match=f"{which}: expected finite"):
        pi.action(np.stack([x, x]), np.stack([v, v]))


@pytest.mark.parametrize("shape", [(2,), (4,), (3, 2), ()])
def test_wrong_state_shapes(shape):
    pi = es.ESPolicy(3, (4,), (3,))
    with pytest.raises(ValueError, match=r"x: expected shape \(\.\.\., 3\)"):
        pi.action(np.zeros(shape), np.zeros(3))
    with pytest.raises(ValueError, match=r"v: expected shape \(\.\.\., 3\)"):
        pi.action(np.zeros(3), np.zeros(shape))


def test_bad_parameter_vectors():
    pi = es.ESPolicy(3, (4,), (3,))
    with pytest.raises(ValueError, match=rf"theta: expected shape \({pi.num_params},\), got shape \(5,\)"):
        pi.set_params(np.zeros(5))
    theta = pi.get_params()
    theta[7] = np.nan
    with pytest.raises(ValueError, match="theta: expected finite values, got nan at index"):
        pi.set_params(theta)
    with pytest.raises(ValueError, match="theta"):
        pi.set_params("abc")


def test_overflow_raises_instead_of_returning_inf():
    pi = es.ESPolicy(2, (4,), (3,))
    pi.set_params(np.full(pi.num_params, 1e200))
    with pytest.raises(es.NonFiniteOutputError, match="action"):
        pi.action(np.ones(2), np.ones(2))
    with pytest.raises(es.NonFiniteOutputError):
        pi.action_reference(np.ones(2), np.ones(2))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eta_bounds": (5.0, 1e-3)}, "eta_bounds"),
        ({"eta_bounds": (0.0, 1.0)}, "eta_bounds"),
        ({"eta_bounds": (1.0,)}, "eta_bounds"),
        ({"eta_init": -0.1}, "eta_init"),
        ({"eta_init": [0.1, 0.2]}, "eta_init"),
        ({"smoothing": 0.0}, "smoothing"),
        ({"d_min": 0.0}, "d_min"),
        ({"d_min": -1e-3}, "d_min"),
        ({"eps": 0.0}, "eps"),
        ({"recenter": "sometimes"}, "recenter"),
        ({"icnn_hidden": (0,)}, "icnn_hidden"),
        ({"damping_hidden": ()}, "damping_hidden"),
    ],
)
def test_invalid_policy_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        es.ESPolicy(3, **{"icnn_hidden": (4,), "damping_hidden": (3,), **kwargs})
