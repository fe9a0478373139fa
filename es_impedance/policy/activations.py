"""Scalar activations for input-convex networks: each declares its mathematical facts
(in the spirit of cvxpy's atoms) and its compiled twin, in ONE module, registered once.

An ICNN layer ``z_{k+1} = g(W_z z_k + W_x x + b)`` is convex in ``x`` when ``g`` is
convex and nondecreasing and ``W_z >= 0``. Those facts are *declared* here so that the
construction can be checked from declarations, and ``verify`` checks the declarations
against behaviour.

An activation provides the value ``g``, the first derivative ``dg`` and the second
derivative ``d2g`` in numpy (float64, elementwise, any shape), a torch version of ``g``
for autograd references, optionally its exact cvxpy form, and optionally its compiled
twin (:class:`ActivationKernel`: value, slope and curvature as numba functions), which
the compiled action (:mod:`es_impedance.policy.kernel`) inlines.

The registry (this module) is the single source of which activations exist::

    register_activation(name, factory, kernel=None, *, builtin=False)

``factory(**params) -> Activation`` rebuilds the activation from its stored params
(:func:`activation_from_config`, the policy files); ``kernel`` is its compiled twin
(:func:`activation_kernel` looks it up by name: the compiled action is specialised for
it, an unknown name raises); ``builtin`` marks the library's own activations, whose
declared facts are the mathematics stated in their factory's docstring (verify's proofs
rest on them). The built-ins, one module each: :mod:`es_impedance.policy.activation_smooth_relu`
and :mod:`es_impedance.policy.activation_softplus`. A plugin registers its own the same way
in one module (it is then a *registered*, not a built-in, activation: its files load while
its module is imported, and verify checks its declarations behaviourally).
"""

from __future__ import annotations

import math
import threading
import types
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numba.core.registry import CPUDispatcher

from ..exceptions import InvalidInputError

__all__ = [
    "Activation",
    "ActivationKernel",
    "RegisteredActivation",
    "register_activation",
    "unregister_activation",
    "registered",
    "registered_names",
    "builtin_names",
    "activation_kernel",
    "activation_from_config",
    "is_registered_instance",
    "is_builtin_instance",
    "smooth_relu",
    "softplus",
    "KERNEL_NONE",
]

#: kernel number of an activation without a compiled twin (the numpy path serves it)
KERNEL_NONE = -1


def no_constant(params: dict) -> float:
    """The kernel constant of an activation whose compiled functions need none: 0.0."""
    return 0.0


@dataclass(frozen=True, eq=False)
class ActivationKernel:
    """The compiled twin of an activation: three numba (nopython) functions of one float64
    pre-activation ``a`` and one float64 constant ``c``,

        value(a, c) = g(a),   slope(a, c) = g'(a),   curvature(a, c) = g''(a),

    equal to the numpy ``g``, ``dg``, ``d2g`` of the activation (the tests compare them;
    ``verify`` compares the compiled action with the numpy gradient). ``constant(params)``
    gives ``c`` from the activation's params (e.g. the smoothing of the smooth ReLU;
    :func:`no_constant`: 0.0). Declare the functions ``@njit(cache=True, inline="always")``:
    the compiled action inlines them in its ICNN passes (no branch, no indirect call).
    Compared by identity: one object per registered activation.
    """

    value: Any
    slope: Any
    curvature: Any
    constant: Callable[[dict], float] = no_constant

    def __post_init__(self) -> None:
        for name in ("value", "slope", "curvature"):
            fn = getattr(self, name)
            if not isinstance(fn, CPUDispatcher):
                raise InvalidInputError(
                    f"ActivationKernel.{name}: expected a numba-compiled function (numba.njit) of (a, c), "
                    f"got {type(fn).__name__}"
                )
        if not callable(self.constant):
            raise InvalidInputError(
                f"ActivationKernel.constant: expected a function params -> float, got {type(self.constant).__name__}"
            )

    def constant_for(self, params: dict) -> float:
        """The float64 constant ``c`` the compiled functions receive for these params."""
        c = self.constant(params)
        if isinstance(c, bool) or not isinstance(c, (int, float, np.floating, np.integer)) or not math.isfinite(c):
            raise InvalidInputError(f"ActivationKernel.constant({params!r}): expected a finite float, got {c!r}")
        return float(c)


@dataclass(frozen=True)
class RegisteredActivation:
    """One registry entry (see the module docstring). ``number``: its registration
    number (stable for a process; the compiled kernel's tables record it)."""

    name: str
    factory: Callable[..., "Activation"] = field(compare=False)
    kernel: ActivationKernel | None = field(compare=False)
    builtin: bool
    number: int
    module: str


_REGISTRY: dict[str, RegisteredActivation] = {}
_LOCK = threading.Lock()


@dataclass(frozen=True)
class Activation:
    """A scalar activation with declared mathematical facts.

    Attributes:
        name: identifier stored in policy files (the registry name of its factory).
        params: the activation's settings (stored in policy files).
        g, dg, d2g: numpy value, first and second derivative (elementwise).
        torch_g: torch value (for autograd references).
        convex: declared convex on R.
        nondecreasing: declared nondecreasing on R.
        value_at_zero: declared g(0).
        slope_at_zero: declared g'(0).
        slope_bound: declared sup |g'| (None if unbounded).
        curvature_bound: declared sup g'' (None if unbounded).
        kernel: name of the registered activation whose compiled twin serves this one
            (normally its own name), or None (the numpy path is used). A name that is
            not registered with a compiled twin raises.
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
    kernel: str | None = None
    c1: bool | None = None
    dcp: Callable | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kernel is not None:
            activation_kernel(self.kernel)  # raises for a name with no registered compiled twin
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


# ============================================================================ registry
def register_activation(name: str, factory: Callable[..., Activation], kernel: ActivationKernel | None = None, *,
                        builtin: bool = False) -> RegisteredActivation:
    """Register ``factory(**params) -> Activation`` as activation ``name`` with its compiled
    twin ``kernel`` (None: numpy path only). An activation is registered once: registering
    a taken name raises, except from the same factory (a reload of its module).

    ``builtin=True`` is for the library's own activations only (a factory defined in
    ``es_impedance``): verify's proofs rest on a built-in's declarations, which the library
    states and tests; a plugin's declarations are checked behaviourally instead.
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise InvalidInputError(f"activation name: expected a non-empty string, got {name!r}")
    if not callable(factory):
        raise InvalidInputError(f"activation {name!r}: factory expected a function params -> Activation, got {factory!r}")
    if kernel is not None and not isinstance(kernel, ActivationKernel):
        raise InvalidInputError(
            f"activation {name!r}: kernel expected an ActivationKernel or None, got {type(kernel).__name__}")
    if not isinstance(builtin, bool):
        raise InvalidInputError(f"activation {name!r}: builtin expected True or False, got {builtin!r}")
    module = getattr(factory, "__module__", None) or ""
    if builtin and not module.startswith("es_impedance."):
        raise InvalidInputError(
            f"activation {name!r}: builtin=True is reserved for the library's own activations (factory in "
            f"es_impedance, got module {module!r}); register a plugin's activation with builtin=False: its "
            "declarations are then checked behaviourally, never trusted for a proof")
    with _LOCK:
        old = _REGISTRY.get(name)
        if old is not None and (old.module, old.factory.__qualname__) != (module, factory.__qualname__):
            raise InvalidInputError(
                f"activation {name!r} is already registered (by {old.module}); an activation is registered once")
        number = old.number if old is not None else 1 + max((e.number for e in _REGISTRY.values()), default=-1)
        entry = RegisteredActivation(name, factory, kernel, builtin, number, module)
        _REGISTRY[name] = entry
    return entry


def unregister_activation(name: str) -> None:
    """Remove a registered plugin activation (for plugins under test). Built-ins stay."""
    with _LOCK:
        entry = _REGISTRY.get(name)
        if entry is not None and entry.builtin:
            raise InvalidInputError(f"activation {name!r} is built-in and cannot be unregistered")
        _REGISTRY.pop(name, None)


def registered(name: str) -> RegisteredActivation:
    """The registry entry of ``name``; InvalidInputError naming the known ones if none."""
    entry = _REGISTRY.get(name) if isinstance(name, str) else None
    if entry is None:
        raise InvalidInputError(f"activation: unknown name {name!r}; known: {sorted(_REGISTRY)}")
    return entry


def registered_names() -> tuple[str, ...]:
    """Names of every registered activation (built-in and plugins), sorted."""
    return tuple(sorted(_REGISTRY))


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in activations, sorted."""
    return tuple(sorted(n for n, e in _REGISTRY.items() if e.builtin))


def activation_kernel(name: str) -> ActivationKernel:
    """The compiled twin registered with activation ``name``. InvalidInputError when
    ``name`` is not registered or was registered without one (never a fall-through to
    another activation's kernel)."""
    entry = _REGISTRY.get(name) if isinstance(name, str) else None
    if entry is None or entry.kernel is None:
        compiled = sorted(n for n, e in _REGISTRY.items() if e.kernel is not None)
        raise InvalidInputError(
            f"kernel: {name!r} is not a registered activation with a compiled twin (registered with one: "
            f"{compiled}); use kernel=None for the numpy path"
        )
    return entry.kernel


def activation_from_config(config: dict) -> Activation:
    """Rebuild a registered activation from ``Activation.to_config()``."""
    if not isinstance(config, dict) or "name" not in config:
        raise InvalidInputError(
            f"activation config: expected a dict with a 'name', got {config!r}"
        )
    return registered(config["name"]).factory(**config.get("params", {}))


# ============================================================================ genuine instances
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


def is_registered_instance(act) -> bool:
    """True when ``act`` is exactly what its registered factory builds from its params:
    the exact :class:`Activation` type, a registered name, every declared fact (and the
    compiled twin's name) equal AND every function (g, dg, d2g, torch_g, dcp) the
    factory's own code with the same bound parameters. A look-alike
    (``dataclasses.replace(smooth_relu(0.01), g=...)``, which compares equal because the
    functions are ``compare=False``) is not. Such an activation is rebuilt faithfully from
    its config (policy files)."""
    if type(act) is not Activation:
        return False
    entry = _REGISTRY.get(act.name) if isinstance(act.name, str) else None
    if entry is None or not isinstance(act.params, dict):
        return False
    try:
        ref = entry.factory(**act.params)
    except (TypeError, ValueError):
        return False
    if type(ref) is not Activation or ref != act:
        return False
    return all(_same_function(getattr(act, f), getattr(ref, f)) for f in _FUNCTION_FIELDS)


def is_builtin_instance(act) -> bool:
    """True when ``act`` is a genuine instance (:func:`is_registered_instance`) of a
    built-in activation, declared C^1: its declared facts are the mathematics stated in
    its factory's docstring."""
    if not is_registered_instance(act):
        return False
    return _REGISTRY[act.name].builtin and act.c1 is True


# The built-ins register themselves (one module each); imported last, as they use the above.
from .activation_smooth_relu import smooth_relu  # noqa: E402
from .activation_softplus import softplus  # noqa: E402
