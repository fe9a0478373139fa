"""Hand-built networks shared by several test files."""

import numpy as np

import es_impedance as es


def softplus_bowl(dim, hidden, seed) -> es.ICNNPotential:
    """A softplus ICNN that provably attains its minimum: the first layer contains
    softplus(+-x_i) (their sum is >= |x|_1), every effective z-weight is >= 0.1 and the
    later x-weights are small (|.| <= 0.002 per entry), so every layer grows at least
    linearly in |x|; random biases move the minimum."""
    net = es.ICNNPotential(dim, hidden, bias=True, activation=es.softplus(), seed=seed)
    rng = np.random.default_rng(seed + 77)
    theta = net.get_params()
    for b in net.layout.blocks:
        v = theta[b.offset : b.stop]
        if b.name.startswith("b"):
            v[:] = rng.normal(size=b.size)
        elif b.name.startswith("Wz"):
            v[:] = np.abs(v) + 0.1
        elif b.name == "Wx0":
            W = v.reshape(b.shape)
            W[:dim] = np.eye(dim)
            W[dim : 2 * dim] = -np.eye(dim)
        else:
            v[:] *= 0.002
    net.set_params(theta)
    return net


def softplus_policy(dim=2, seed=0, hidden=(8, 8)) -> es.ESPolicy:
    """Softplus ESPolicy that attains its minimum: softplus(+-x_i) units in the first layer,
    z-weights >= 0.1, tiny later x-weights (:func:`softplus_bowl`), re-centred."""
    pi = es.ESPolicy(dim, hidden, (4,), icnn_bias=True, activation=es.softplus(), seed=seed, recenter="manual")
    theta = pi.get_params()
    pot = pi.layout["potential"]
    theta[pot.offset : pot.stop] = softplus_bowl(dim, hidden, seed).get_params()
    pi.set_params(theta)
    pi.recenter()
    return pi
