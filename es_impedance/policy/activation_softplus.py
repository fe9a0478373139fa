"""Softplus g(y) = log(1 + exp(y)): its facts, numpy / torch / cvxpy forms and compiled
twin, registered as a built-in."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .activations import Activation, ActivationKernel, register_activation

__all__ = ["softplus", "KERNEL"]

NAME = "softplus"


@njit(cache=True, inline="always")
def value(a, c):
    """g(a) = log(1 + exp(a)), without overflow for large |a| (c unused)."""
    if a > 0.0:
        return a + math.log1p(math.exp(-a))
    return math.log1p(math.exp(a))


@njit(cache=True, inline="always")
def slope(a, c):
    """g'(a) = 1 / (1 + exp(-a)), the logistic sigmoid (c unused)."""
    if a >= 0.0:
        return 1.0 / (1.0 + math.exp(-a))
    e = math.exp(a)
    return e / (1.0 + e)


@njit(cache=True, inline="always")
def curvature(a, c):
    """g''(a) = sigma(a) sigma(-a) (c unused)."""
    return slope(a, c) * slope(-a, c)


#: the compiled twin (no kernel constant)
KERNEL = ActivationKernel(value, slope, curvature)


def _cvxpy():
    import cvxpy

    return cvxpy


def softplus() -> Activation:
    """Softplus g(y) = log(1 + exp(y)).

    Convex, nondecreasing, smooth, 0 < g' < 1, 0 < g'' <= 1/4, but g(0) = log 2 and
    g'(0) = 1/2: an ICNN with softplus needs re-centring even without biases.
    """

    def g(y):
        return np.logaddexp(0.0, np.asarray(y, dtype=np.float64))

    def dg(y):  # logistic sigmoid, relatively accurate for very negative y
        return np.exp(-np.logaddexp(0.0, -np.asarray(y, dtype=np.float64)))

    def d2g(y):
        y = np.asarray(y, dtype=np.float64)
        return dg(y) * dg(-y)

    def torch_g(y):
        import torch

        return torch.nn.functional.softplus(y)

    return Activation(
        name=NAME,
        params={},
        g=g,
        dg=dg,
        d2g=d2g,
        torch_g=torch_g,
        convex=True,
        nondecreasing=True,
        value_at_zero=math.log(2.0),
        slope_at_zero=0.5,
        slope_bound=1.0,
        curvature_bound=0.25,
        kernel=NAME,
        c1=True,
        dcp=lambda y: _cvxpy().logistic(y),
    )


register_activation(NAME, softplus, KERNEL, builtin=True)
