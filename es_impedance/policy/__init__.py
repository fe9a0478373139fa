"""The energy-shaping policy: u = -S x - grad Psi(x) - D(v) v.

    activations     scalar activations that declare their facts (and their compiled kernel)
    potential       the input-convex potential Psi (ICNN)
    damping         D(v) = L(v) L(v)^T + d_min I
    es_policy       ESPolicy (the policy) and Centering
    centering       the exact convex program locating argmin Psi (cvxpy; loaded lazily)
    params          flat parameter layouts
    kernel          the compiled (numba) action and its tables
    files           save_policy / load_policy (safetensors; loaded lazily)
    torch_reference the autograd reference of the law (torch; loaded lazily)

Importing this package loads neither cvxpy, safetensors nor torch.
"""

from __future__ import annotations

import importlib

from .activations import Activation, smooth_relu, softplus
from .damping import DampingNetwork
from .es_policy import Centering, ESPolicy
from .potential import ICNNPotential

_LAZY = {"save_policy": "files", "load_policy": "files", "locate_minimum": "centering",
         "MinimumResult": "centering"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Activation", "Centering", "DampingNetwork", "ESPolicy", "ICNNPotential", "smooth_relu", "softplus",
           *_LAZY]
