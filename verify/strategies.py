"""Hypothesis strategies for the verification layer: policies, states, inertias and
passive contacts.

Batches are vectorised: a strategy draws a handful of numbers (magnitude exponents, a
numpy seed and a few explicit rows that hypothesis can shrink and steer with
``hypothesis.target``) and builds a whole batch from them with numpy, so that one
example evaluates many states in a single policy call.

Magnitudes are drawn log-uniformly: a state strategy with magnitudes in [1e-6, 1e4]
covers every decade equally, including axis-aligned rows (a component exactly zero) and,
optionally, the zero state itself.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

import es_impedance as es

from .systems import (
    LagrangianSystem,
    PassiveEnvironment,
    RandomInertia,
    random_environment,
    random_inertia,
)

__all__ = [
    "unit_rows",
    "log_uniform",
    "seeds",
    "states",
    "directions",
    "state_pairs",
    "inertias",
    "environments",
    "systems",
    "activations",
    "parameter_vectors",
    "es_policies",
]

_SEED_MAX = 2**32 - 1


def seeds() -> st.SearchStrategy[int]:
    """Seeds for numpy Generators."""
    return st.integers(0, _SEED_MAX)


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats in [lo, hi] (0 < lo <= hi) uniform in log10."""
    if not (0 < lo <= hi):
        raise es.InvalidInputError(f"log_uniform: expected 0 < lo <= hi, got lo={lo!r}, hi={hi!r}")
    a, b = math.log10(lo), math.log10(hi)
    return st.floats(a, b, allow_nan=False, allow_infinity=False).map(lambda e: float(min(max(10.0**e, lo), hi)))


def unit_rows(rng: np.random.Generator, batch: int, dim: int, axis_fraction: float) -> np.ndarray:
    """(batch, dim) unit vectors drawn from ``rng``: Gaussian directions, each row replaced
    with probability ``axis_fraction`` by a signed coordinate axis (dimensionless)."""
    d = rng.standard_normal((batch, dim))
    axis = rng.random(batch) < axis_fraction
    if axis.any():
        idx = rng.integers(0, dim, int(axis.sum()))
        e = np.zeros((int(axis.sum()), dim))
        e[np.arange(e.shape[0]), idx] = rng.choice([-1.0, 1.0], e.shape[0])
        d[axis] = e
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    n[n == 0] = 1.0
    return d / n


def _explicit_direction(draw, dim: int) -> np.ndarray:
    comps = draw(st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=dim, max_size=dim))
    d = np.asarray(comps, dtype=np.float64)
    n = float(np.linalg.norm(d))
    if not math.isfinite(n) or n < 1e-150:
        d = np.zeros(dim)
        d[0] = 1.0
        return d
    return d / n


@st.composite
def directions(draw, dim: int, batch: int = 16, axis_fraction: float = 0.2, explicit: int = 1) -> np.ndarray:
    """Unit vectors, shape (batch, dim)."""
    rng = np.random.default_rng(draw(seeds()))
    out = unit_rows(rng, batch, dim, axis_fraction)
    for i in range(min(explicit, batch)):
        out[i] = _explicit_direction(draw, dim)
    return out


@st.composite
def states(
    draw,
    dim: int,
    batch: int = 32,
    min_magnitude: float = 1e-6,
    max_magnitude: float = 1e4,
    include_zero: bool = False,
    explicit: int = 2,
    axis_fraction: float = 0.2,
) -> np.ndarray:
    """States (positions or velocities) of shape (batch, dim) with norms log-uniform in
    a drawn sub-range of [min_magnitude, max_magnitude].

    The first ``explicit`` rows are drawn element by element by hypothesis (so they
    shrink and respond to ``target``); the rest come from a numpy Generator seeded by
    hypothesis. A fraction of rows is axis-aligned; with ``include_zero`` the last row is 0.
    """
    lo, hi = math.log10(min_magnitude), math.log10(max_magnitude)
    e1 = draw(st.floats(lo, hi, allow_nan=False))
    e2 = draw(st.floats(lo, hi, allow_nan=False))
    a, b = min(e1, e2), max(e1, e2)
    if b - a < 0.5 * (hi - lo) and draw(st.booleans()):
        a, b = lo, hi  # often cover the whole range
    rng = np.random.default_rng(draw(seeds()))
    mags = 10.0 ** rng.uniform(a, b, batch)
    X = unit_rows(rng, batch, dim, axis_fraction) * mags[:, None]
    for i in range(min(explicit, batch)):
        e = draw(st.floats(lo, hi, allow_nan=False))
        X[i] = 10.0**e * _explicit_direction(draw, dim)
    if include_zero:
        X[-1] = 0.0
    return X


@st.composite
def state_pairs(
    draw,
    dim: int,
    batch: int = 32,
    min_magnitude: float = 1e-6,
    max_magnitude: float = 1e4,
    min_separation: float = 1e-8,
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (a, b) of states, each (batch, dim): half independent far pairs, half
    b = a + delta with |delta| log-uniform between min_separation and (|a| + 1)
    (relative to max_magnitude's unit), so both local and global structure is probed."""
    a = draw(states(dim, batch, min_magnitude, max_magnitude))
    far = draw(states(dim, batch, min_magnitude, max_magnitude, explicit=1))
    rng = np.random.default_rng(draw(seeds()))
    near_frac = draw(st.floats(0.0, 1.0))
    hi = np.log10(np.linalg.norm(a, axis=-1) + 1.0)
    lo = math.log10(min_separation)
    sep = 10.0 ** (lo + (hi - lo) * rng.random(batch))
    near = a + unit_rows(rng, batch, dim, 0.2) * sep[:, None]
    use_near = rng.random(batch) < near_frac
    b = np.where(use_near[:, None], near, far)
    return a, b


@st.composite
def inertias(
    draw,
    dim: int,
    mass_scale: tuple[float, float] = (1e-2, 1e2),
    length_scale: float = 1.0,
) -> RandomInertia:
    """Random SPD configuration-dependent inertias (see :func:`verify.systems.random_inertia`)."""
    ms = draw(log_uniform(*mass_scale))
    coupling = draw(st.one_of(st.just(0.0), st.floats(1e-3, 1.5)))
    ell = length_scale * draw(log_uniform(0.1, 10.0))
    floor = draw(log_uniform(0.01, 1.0))
    rng = np.random.default_rng(draw(seeds()))
    return random_inertia(rng, dim, ms, coupling, ell, floor)


@st.composite
def environments(
    draw,
    dim: int,
    stiffness: tuple[float, float] = (1e-2, 1e2),
    damping: tuple[float, float] = (1e-3, 1e1),
    max_springs: int = 2,
    max_walls: int = 2,
    length_scale: float = 1.0,
) -> PassiveEnvironment:
    """Random passive contacts: springs, a damper, one-sided penalty walls."""
    k = draw(log_uniform(*stiffness))
    b = draw(log_uniform(*damping))
    ns = draw(st.integers(0, max_springs))
    nw = draw(st.integers(0, max_walls))
    rng = np.random.default_rng(draw(seeds()))
    return random_environment(rng, dim, ns, nw, k, b, length_scale)


@st.composite
def systems(
    draw,
    dim: int,
    mass_scale: tuple[float, float] = (1e-2, 1e2),
    stiffness: tuple[float, float] = (1e-2, 1e2),
    damping: tuple[float, float] = (1e-3, 1e1),
    length_scale: float = 1.0,
) -> LagrangianSystem:
    """A random fully actuated Lagrangian system with random passive contacts."""
    inertia = draw(inertias(dim, mass_scale, length_scale))
    env = draw(environments(dim, stiffness, damping, length_scale=length_scale))
    desc = {
        "mass_floor": float(inertia.m0),
        "springs": int(env.spring_anchors.shape[0]),
        "walls": int(env.wall_normals.shape[0]),
    }
    return LagrangianSystem(inertia, env, desc)


def activations(names: Sequence[str] = ("smooth_relu", "softplus")) -> st.SearchStrategy[es.Activation]:
    """Built-in ICNN activations (smooth ReLU with a random smoothing, softplus)."""
    options = []
    if "smooth_relu" in names:
        options.append(log_uniform(1e-3, 1.0).map(es.smooth_relu))
    if "softplus" in names:
        options.append(st.just(es.softplus()))
    if not options:
        raise es.InvalidInputError(f"names: expected some of ('smooth_relu', 'softplus'), got {names!r}")
    return st.one_of(options)


@st.composite
def parameter_vectors(
    draw,
    policy: es.ESPolicy,
    magnitudes: tuple[float, float] = (1e-3, 1e3),
    eta_range: tuple[float, float] = (1e-5, 1e2),
) -> np.ndarray:
    """A parameter vector for ``policy``'s architecture: the policy's own initial weights
    re-drawn and scaled block by block by factors log-uniform in ``magnitudes``; biases
    (ICNN and damping) drawn non-zero at those scales; raw eta log-uniform in
    ``eta_range`` with random signs (so both clamps are exercised)."""
    rng = np.random.default_rng(draw(seeds()))
    theta = policy.get_params()
    for row in policy.parameter_table():
        name, start, stop = row["name"], row["start"], row["stop"]
        size = stop - start
        if name == "eta":
            mags = 10.0 ** rng.uniform(math.log10(eta_range[0]), math.log10(eta_range[1]), size)
            signs = np.where(rng.random(size) < 0.1, -1.0, 1.0)
            theta[start:stop] = signs * mags
            continue
        factor = draw(log_uniform(*magnitudes))
        leaf = name.rsplit(".", 1)[-1]
        if leaf.startswith("b"):
            theta[start:stop] = factor * rng.standard_normal(size)
        else:
            a = math.sqrt(6.0 / (1 + size))  # xavier-like spread, then scaled
            theta[start:stop] = factor * rng.uniform(-1.0, 1.0, size) * max(a, 0.3)
    return theta


@st.composite
def es_policies(
    draw,
    dims: tuple[int, int] = (1, 4),
    icnn_layers: tuple[int, int] = (1, 2),
    icnn_widths: tuple[int, int] = (1, 12),
    damping_layers: tuple[int, int] = (1, 2),
    damping_widths: tuple[int, int] = (1, 8),
    magnitudes: tuple[float, float] = (1e-3, 1e3),
    biased: bool | None = False,
    activation_names: Sequence[str] = ("smooth_relu",),
    eps_range: tuple[float, float] = (1e-4, 1e-1),
    d_min_range: tuple[float, float] = (1e-4, 1e-1),
) -> es.ESPolicy:
    """Correctly built :class:`es_impedance.ESPolicy` objects of random sizes and
    parameter values (see :func:`parameter_vectors`).

    ``biased``: False (no ICNN biases), True (biases, re-centred by the convex solve) or
    None (either). ``activation_names`` may include "softplus" (needs re-centring too).
    Biased and softplus policies are built with ``recenter="manual"`` and re-centred once
    for their final parameters (this needs :mod:`es_impedance.policy.centering`).
    """
    dim = draw(st.integers(*dims))
    hidden = tuple(draw(st.lists(st.integers(*icnn_widths), min_size=icnn_layers[0], max_size=icnn_layers[1])))
    dhidden = tuple(draw(st.lists(st.integers(*damping_widths), min_size=damping_layers[0], max_size=damping_layers[1])))
    bias = draw(st.booleans()) if biased is None else bool(biased)
    act = draw(activations(activation_names))
    eps = draw(log_uniform(*eps_range))
    d_min = draw(log_uniform(*d_min_range))
    seed = draw(seeds())
    needs = bias or not act.zero_at_zero
    # Built "manual" so that the minimum is located once, for the final parameters.
    pi = es.ESPolicy(
        dim, hidden, dhidden, icnn_bias=bias, seed=seed, activation=act, eps=eps, d_min=d_min,
        recenter="manual" if needs else "auto",
    )
    pi.set_params(draw(parameter_vectors(pi, magnitudes)))
    if needs:
        try:
            pi.recenter()
        except es.MinimumError:
            # e.g. a softplus network decreasing towards its infimum at infinity: no
            # minimum to centre on, so not a correctly built policy; draw another.
            assume(False)
    return pi
