"""The smooth ReLU ("ReHU", Kolter & Manek 2019), the library's default ICNN activation:
its facts, numpy / torch / cvxpy forms and compiled twin, registered as a built-in."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._validation import positive_float
from .activations import Activation, ActivationKernel, register_activation

__all__ = ["smooth_relu", "KERNEL"]

NAME = "smooth_relu"


@njit(cache=True, inline="always")
def value(a, d):
    """g(a) with d the smoothing (see :func:`smooth_relu`)."""
    if a <= 0.0:
        return 0.0
    if a < d:
        return a * a / (2.0 * d)
    return a - 0.5 * d


@njit(cache=True, inline="always")
def slope(a, d):
    """g'(a) = clip(a / d, 0, 1)."""
    if a <= 0.0:
        return 0.0
    if a < d:
        return a / d
    return 1.0


@njit(cache=True, inline="always")
def curvature(a, d):
    """g''(a) = 1/d on the quadratic piece 0 < a < d, else 0."""
    if a > 0.0 and a < d:
        return 1.0 / d
    return 0.0


def _smoothing(params: dict) -> float:
    return params["smoothing"]


#: the compiled twin (the kernel constant is the smoothing d)
KERNEL = ActivationKernel(value, slope, curvature, constant=_smoothing)


def _cvxpy():
    import cvxpy

    return cvxpy


def smooth_relu(smoothing: float = 0.01) -> Activation:
    """Smooth ReLU ("ReHU", Kolter & Manek 2019), the Moreau envelope of ReLU::

        g(y) = 0              y <= 0
               y^2 / (2 d)    0 < y < d
               y - d / 2      y >= d

    Convex, nondecreasing, C^1, g(0) = g'(0) = 0, 0 <= g' <= 1, 0 <= g'' <= 1/d.
    Exact DCP form: g(y) = huber(pos(y), d) / (2 d).

    Args:
        smoothing: d > 0, the width of the quadratic piece (unit of the pre-activation).
    """
    d = positive_float(smoothing, "smoothing")

    def g(y):
        y = np.asarray(y, dtype=np.float64)
        return np.where(y <= 0.0, 0.0, np.where(y < d, y * y / (2.0 * d), y - 0.5 * d))

    def dg(y):
        y = np.asarray(y, dtype=np.float64)
        return np.clip(y / d, 0.0, 1.0)

    def d2g(y):
        y = np.asarray(y, dtype=np.float64)
        return np.where((y > 0.0) & (y < d), 1.0 / d, 0.0)

    def torch_g(y):
        import torch

        return torch.where(
            y <= 0.0,
            torch.zeros_like(y),
            torch.where(y < d, y * y / (2.0 * d), y - 0.5 * d),
        )

    return Activation(
        name=NAME,
        params={"smoothing": d},
        g=g,
        dg=dg,
        d2g=d2g,
        torch_g=torch_g,
        convex=True,
        nondecreasing=True,
        value_at_zero=0.0,
        slope_at_zero=0.0,
        slope_bound=1.0,
        curvature_bound=1.0 / d,
        kernel=NAME,
        c1=True,
        dcp=lambda y: _cvxpy().huber(_cvxpy().pos(y), d) / (2.0 * d),
    )


register_activation(NAME, smooth_relu, KERNEL, builtin=True)
