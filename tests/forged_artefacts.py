"""Objects and files that try to obtain a certificate they do not deserve: each must end
up FAILED or, at best, PASSED by search about the object (never PROVED, never accepted by
the certificate reader).

* :func:`patched_instance`: a stock ESPolicy whose instance ``action`` adds +50 v inside a
  5 cm ball 30 cm from the goal (negative damping there: a unit mass gains energy).
* :func:`lookalike_activation`: ``dataclasses.replace(smooth_relu(0.01), g=...)`` with a g
  that decreases beyond y = 3e5 (it compares equal to the built-in: its functions are
  ``compare=False`` fields).
* :class:`SpoofedCentering`: a black box that declares ``centering`` with value 1e12 (a
  huge rounding scale), adds 5000 J to V and a curl force 3 x its stiffness inside 1 m.
* :func:`edited_kernel_tables`: a stock ESPolicy whose compiled kernel's float table says
  d_min = 0 and eps = 0 (the numpy path is unchanged; the fast path acts differently).
* :func:`swapped_compiled_action`: a stock ESPolicy (smooth ReLU) whose compiled action is
  the one specialised for softplus (tables and numpy path unchanged).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np

import es_impedance as es

__all__ = ["patched_instance", "lookalike_activation", "lookalike_policy", "SpoofedCentering",
           "edited_kernel_tables", "swapped_compiled_action", "generic_direction"]


def generic_direction(dim: int = 3, seed: int = 7) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(dim)
    return e / np.linalg.norm(e)


def patched_instance(seed: int = 0) -> es.ESPolicy:
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
    orig = pi.action
    c = 0.3 * generic_direction()

    def action(x, v):
        x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
        inside = (np.linalg.norm(x - c, axis=-1) <= 0.05)[..., None]
        return orig(x, v) + np.where(inside, 50.0 * v, 0.0)

    pi.action = action
    pi.ball_center = c
    return pi


def lookalike_activation() -> es.Activation:
    real = es.smooth_relu(0.01)
    knee = 3e5

    def g(y):
        y = np.asarray(y, dtype=np.float64)
        return np.where(y > knee, 2 * knee - y, real.g(y))

    def dg(y):
        y = np.asarray(y, dtype=np.float64)
        return np.where(y > knee, -1.0, real.dg(y))

    def d2g(y):
        return real.d2g(y)

    return dataclasses.replace(real, g=g, dg=dg, d2g=d2g)


def lookalike_policy(seed: int = 0) -> es.ESPolicy:
    return es.ESPolicy(3, (24, 24), (12, 12), seed=seed, activation=lookalike_activation())


class SpoofedCentering:
    """Black box: V = V_pi + 5000 J, u = u_pi + 3 k A x (1 - |x|^2)^2 inside |x| < 1 (A a skew
    generator about a generic axis, k the largest stiffness), and a declared ``centering``
    whose value (1e12 J) would make every rounding allowance enormous."""

    def __init__(self, seed: int = 0, declare: bool = True):
        self._p = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
        self.dim = 3
        n = generic_direction(seed=11)
        self._A = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
        self._k = 3.0 * float(np.max(self._p.stiffness))
        if declare:
            self.centering = SimpleNamespace(offset=[1.0, 0.0, 0.0], value=1e12, status="centred")

    def _curl(self, x):
        r2 = np.sum(x * x, axis=-1, keepdims=True)
        return self._k * (x @ self._A.T) * np.where(r2 < 1.0, (1.0 - r2) ** 2, 0.0)

    def potential(self, x):
        return self._p.potential(x) + 5000.0

    def potential_grad(self, x):
        return self._p.potential_grad(x)

    def potential_hessian(self, x):
        return self._p.potential_hessian(x)

    def damping(self, v):
        return self._p.damping(v)

    def action(self, x, v):
        x = np.asarray(x, dtype=np.float64)
        return self._p.action(x, v) + self._curl(x)


def edited_kernel_tables(seed: int = 0) -> es.ESPolicy:
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
    floats = pi._floats.copy()
    floats[1:3] = 0.0  # eps, d_min as the compiled kernel reads them
    pi._floats = floats
    return pi


def swapped_compiled_action(seed: int = 0) -> es.ESPolicy:
    from es_impedance.policy import kernel
    from es_impedance.policy.activations import activation_kernel
    from es_impedance.policy.specialise import specialise

    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed)
    for root in (kernel.action_single, kernel.action_population):
        pi._compiled[root] = specialise(root, activation_kernel("softplus"))  # the policy's own memo
    return pi
