"""Scalar activations for input-convex networks, each declaring its curvature and
monotonicity (in the spirit of cvxpy's atoms).

An ICNN layer ``z_{k+1} = g(W_z z_k + W_x x + b)`` is convex in ``x`` when ``g`` is
convex and nondecreasing and ``W_z >= 0``. Those facts are *declared* here so that the
construction can be checked from declarations, and ``verify`` checks the declarations
against behaviour.

Each activation provides the value ``g``, the first derivative ``dg`` and the second
derivative ``d2g`` in numpy (float64, elementwise, any shape) and a torch version of
``g`` for autograd references.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .._validation import positive_float
from ..exceptions import InvalidInputError

__all__ = [
    "Activation",
    "smooth_relu",
    "softplus",
    "activation_from_config",
    "builtin_names",
    "is_builtin_instance",
    "KERNEL_SMOOTH_RELU",
    "KERNEL_SOFTPLUS",
    "KERNEL_NONE",
    "KERNEL_CODES",
]

KERNEL_NONE = -1
KERNEL_SMOOTH_RELU = 0
KERNEL_SOFTPLUS = 1
#: every valid kernel id (the compiled kernels implement exactly these activations)
KERNEL_CODES = frozenset({KERNEL_NONE, KERNEL_SMOOTH_RELU, KERNEL_SOFTPLUS})


@dataclass(frozen=True)
class Activation:
    """A scalar activation with declared mathematical facts.

    Attributes:
        name: identifier stored in policy files.
        params: the activation's settings (stored in policy files).
        g, dg, d2g: numpy value, first and second derivative (elementwise).
        torch_g: torch value (for autograd references).
        convex: declared convex on R.
        nondecreasing: declared nondecreasing on R.
        value_at_zero: declared g(0).
        slope_at_zero: declared g'(0).
        slope_bound: declared sup |g'| (None if unbounded).
        curvature_bound: declared sup g'' (None if unbounded).
        kernel_code: id of a compiled fast path (one of KERNEL_CODES), or KERNEL_NONE
            (the numpy path is used). Any other value raises.
        c1: declared continuously differentiable (True), declared not C^1 (False, e.g.
            plain ReLU: the stability proof needs a C^1 potential), or undeclared (None).
        dcp: the exact disciplined-convex form ``dcp(y) -> cvxpy expression`` used by
            ``locate_minimum`` (None: no exact convex-program form).
    """

    name: str
    params: dict
    g: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    dg: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    d2g: Callable[[np.ndarray], np.ndarray] = field(repr=False, compare=False)
    torch_g: Callable = field(repr=False, compare=False)
    convex: bool
    nondecreasing: bool
    value_at_zero: float
    slope_at_zero: float
    slope_bound: float | None
    curvature_bound: float | None
    kernel_code: int = KERNEL_NONE
    c1: bool | None = None
    dcp: Callable | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if isinstance(self.kernel_code, bool) or self.kernel_code not in KERNEL_CODES:
            raise InvalidInputError(
                f"kernel_code: expected one of {sorted(KERNEL_CODES)} (KERNEL_NONE = {KERNEL_NONE}: no compiled "
                f"fast path), got {self.kernel_code!r}"
            )
        if self.c1 not in (True, False, None):
            raise InvalidInputError(f"c1: expected True, False or None, got {self.c1!r}")

    @property
    def builtin(self) -> bool:
        """True when this is a genuine built-in activation (:func:`is_builtin_instance`):
        its declared facts are the mathematical facts stated in its factory's docstring."""
        return is_builtin_instance(self)

    @property
    def zero_at_zero(self) -> bool:
        """True when g(0) = 0 and g'(0) = 0: an unbiased ICNN then has Psi(0) = 0 and
        grad Psi(0) = 0 exactly, with no re-centring."""
        return self.value_at_zero == 0.0 and self.slope_at_zero == 0.0

    @property
    def icnn_admissible(self) -> bool:
        """Declared convex and nondecreasing: admissible in every ICNN layer."""
        return self.convex and self.nondecreasing

    def to_config(self) -> dict:
        return {"name": self.name, "params": dict(self.params)}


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
        name="smooth_relu",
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
        kernel_code=KERNEL_SMOOTH_RELU,
        c1=True,
        dcp=lambda y: _cvxpy().huber(_cvxpy().pos(y), d) / (2.0 * d),
    )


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
        name="softplus",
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
        kernel_code=KERNEL_SOFTPLUS,
        c1=True,
        dcp=lambda y: _cvxpy().logistic(y),
    )


def _cvxpy():
    import cvxpy

    return cvxpy


_FACTORIES = {"smooth_relu": smooth_relu, "softplus": softplus}


_FUNCTION_FIELDS = ("g", "dg", "d2g", "torch_g", "dcp")


def _same_function(a, b) -> bool:
    """True when ``a`` and ``b`` are the same code with equal bound values: both plain
    Python functions made by the same ``def``/``lambda`` of a factory (identical code
    object, globals and defaults) whose closure cells hold equal values. Equality of the
    dataclass is NOT this test: its function fields are ``compare=False``."""
    if a is None or b is None:
        return a is None and b is None
    if type(a) is not types.FunctionType or type(b) is not types.FunctionType:
        return False
    if a.__code__ is not b.__code__ or a.__globals__ is not b.__globals__:
        return False
    if a.__defaults__ != b.__defaults__ or a.__kwdefaults__ != b.__kwdefaults__:
        return False
    ca, cb = a.__closure__ or (), b.__closure__ or ()
    if len(ca) != len(cb):
        return False
    for x, y in zip(ca, cb):
        try:
            vx, vy = x.cell_contents, y.cell_contents
        except ValueError:  # an empty cell
            return False
        if isinstance(vx, types.FunctionType) or isinstance(vy, types.FunctionType):
            if not _same_function(vx, vy):
                return False
        elif type(vx) is not type(vy) or vx != vy:
            return False
    return True


def is_builtin_instance(act) -> bool:
    """True when ``act`` is exactly what its registered factory builds from its params:
    the exact :class:`Activation` type, a registered name, every declared fact equal AND
    every function (g, dg, d2g, torch_g, dcp) the factory's own code with the same bound
    parameters. A look-alike (``dataclasses.replace(smooth_relu(0.01), g=...)``, which
    compares equal because the functions are ``compare=False``) is not built-in."""
    if type(act) is not Activation:
        return False
    factory = _FACTORIES.get(act.name)
    if factory is None or not isinstance(act.params, dict):
        return False
    try:
        ref = factory(**act.params)
    except (TypeError, ValueError):
        return False
    if ref != act or act.c1 is not True:
        return False
    return all(_same_function(getattr(act, f), getattr(ref, f)) for f in _FUNCTION_FIELDS)


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in activations (the factories :func:`activation_from_config` knows)."""
    return tuple(sorted(_FACTORIES))


def activation_from_config(config: dict) -> Activation:
    """Rebuild a built-in activation from ``Activation.to_config()``."""
    if not isinstance(config, dict) or "name" not in config:
        raise InvalidInputError(
            f"activation config: expected a dict with a 'name', got {config!r}"
        )
    name = config["name"]
    if name not in _FACTORIES:
        raise InvalidInputError(
            f"activation: unknown name {name!r}; known: {sorted(_FACTORIES)}"
        )
    return _FACTORIES[name](**config.get("params", {}))
