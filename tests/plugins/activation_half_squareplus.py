"""A compiled ICNN activation in one module (the extension test of the activation
registry, es_impedance.policy.activations): the "half squareplus"

    g(y) = 0                          y <= 0
           sqrt(y^2 + b^2) - b        y > 0      (= y^2 / (sqrt(y^2 + b^2) + b), no cancellation)

convex, nondecreasing, C^1 (g'' jumps from 0 to 1/b at 0), g(0) = g'(0) = 0,
0 <= g' < 1, 0 <= g'' <= 1/b; exact DCP form ||(pos(y), b)||_2 - b.

Its numpy, torch and cvxpy forms, its compiled twin (value, slope, curvature) and its
registration are all here. Registered as a plugin (builtin=False): verify checks its
declarations behaviourally and withholds the proofs that rest on them. Imported by
``import plugins.activation_half_squareplus`` (or ``VERIFY_PLUGINS=plugins.activation_half_squareplus``)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from es_impedance.policy.activations import Activation, ActivationKernel, register_activation

NAME = "half_squareplus"


@njit(cache=True, inline="always")
def value(a, b):
    if a <= 0.0:
        return 0.0
    return a * (a / (math.hypot(a, b) + b))


@njit(cache=True, inline="always")
def slope(a, b):
    if a <= 0.0:
        return 0.0
    return a / math.hypot(a, b)


@njit(cache=True, inline="always")
def curvature(a, b):
    if a <= 0.0:
        return 0.0
    h = math.hypot(a, b)
    return (b / h) * (b / h) / h


def _width(params: dict) -> float:
    return params["width"]


KERNEL = ActivationKernel(value, slope, curvature, constant=_width)


def half_squareplus(width: float = 0.05) -> Activation:
    """The half squareplus with width b = ``width`` > 0 (see the module docstring)."""
    b = float(width)
    if not (math.isfinite(b) and b > 0.0):
        raise ValueError(f"width: expected a finite number > 0, got {width!r}")

    def g(y):
        y = np.asarray(y, dtype=np.float64)
        pos = np.maximum(y, 0.0)
        return pos * (pos / (np.hypot(pos, b) + b))

    def dg(y):
        y = np.asarray(y, dtype=np.float64)
        pos = np.maximum(y, 0.0)
        return pos / np.hypot(pos, b)

    def d2g(y):
        y = np.asarray(y, dtype=np.float64)
        h = np.hypot(y, b)
        return np.where(y > 0.0, (b / h) * (b / h) / h, 0.0)

    def torch_g(y):
        import torch

        pos = torch.clamp(y, min=0.0)
        return pos * (pos / (torch.hypot(pos, torch.full_like(pos, b)) + b))

    def dcp(y):
        import cvxpy as cp

        pos = cp.pos(y)
        return cp.norm(cp.vstack([pos, np.full(pos.shape, b)]), 2, axis=0) - b

    return Activation(
        name=NAME, params={"width": b}, g=g, dg=dg, d2g=d2g, torch_g=torch_g,
        convex=True, nondecreasing=True, value_at_zero=0.0, slope_at_zero=0.0,
        slope_bound=1.0, curvature_bound=1.0 / b, kernel=NAME, c1=True, dcp=dcp,
    )


register_activation(NAME, half_squareplus, KERNEL)
