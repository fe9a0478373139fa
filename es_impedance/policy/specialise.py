"""Compiled functions specialised for one activation: the dispatch of the compiled action.

The compiled ICNN passes (:mod:`es_impedance.policy.kernel`) evaluate the activation
through three placeholders,

    activation_value(a, c) = g(a),  activation_slope(a, c) = g'(a),  activation_curvature(a, c) = g''(a),

(a: float64 pre-activation, c: the activation's float64 kernel constant). ``specialise(root,
kernel)`` returns a copy of the compiled function ``root`` in which

* each placeholder is the registered :class:`~es_impedance.policy.activations.ActivationKernel`'s
  own function (``value``, ``slope``, ``curvature``), and
* each compiled function that ``root`` calls by global name and that reaches a placeholder
  (transitively) is such a copy too; the others are shared.

So ONE implementation of the action, and of its compiled callers (the Cartesian law in
:mod:`es_impedance.control.law_kernel`, its goal step), serves every registered activation
with the activation inlined: no branch on an activation code, no indirect call per neuron,
and no activation it was not specialised for. An unspecialised function raises when it
reaches a placeholder (RuntimeError "activation placeholder ..."), never falls through to
some activation. Calls through a module attribute (``mod.fn(...)``) inside compiled code
are not followed: call compiled functions by their imported name.

Caching: each copy is cached on disk by numba as ``<qualname>__<activation>_<digest>``,
the digest covering the source files of every compiled function involved (the call tree and
the activation's functions), so an edit of any of them compiles afresh; a copy whose sources
cannot be read is compiled per process.
"""

from __future__ import annotations

import hashlib
import re
import threading
import types
from typing import Any

from numba import njit
from numba.core.registry import CPUDispatcher

__all__ = ["activation_value", "activation_slope", "activation_curvature", "specialise", "PLACEHOLDERS"]


@njit(cache=True, inline="always")
def activation_value(a, c):
    """Placeholder of g(a) (see the module docstring): raises unless specialised."""
    raise RuntimeError("activation placeholder reached: call the kernel through specialise(root, kernel)")


@njit(cache=True, inline="always")
def activation_slope(a, c):
    """Placeholder of g'(a): raises unless specialised."""
    raise RuntimeError("activation placeholder reached: call the kernel through specialise(root, kernel)")


@njit(cache=True, inline="always")
def activation_curvature(a, c):
    """Placeholder of g''(a): raises unless specialised."""
    raise RuntimeError("activation placeholder reached: call the kernel through specialise(root, kernel)")


#: placeholder -> the ActivationKernel attribute that replaces it
PLACEHOLDERS = {activation_value: "value", activation_slope: "slope", activation_curvature: "curvature"}

_LOCK = threading.RLock()
_SPECIALISED: dict[tuple[Any, Any], Any] = {}
_REACHES: dict[Any, bool] = {}


def _global_names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _global_names(const)
    return names


def _callees(fn) -> list:
    """Compiled functions ``fn`` refers to by global name."""
    py = fn.py_func
    g = py.__globals__
    return [g[n] for n in sorted(_global_names(py.__code__)) if isinstance(g.get(n), CPUDispatcher)]


def _reaches_placeholder(fn) -> bool:
    if fn in PLACEHOLDERS:
        return True
    known = _REACHES.get(fn)
    if known is None:
        _REACHES[fn] = False  # a recursive cycle reaches nothing new
        known = _REACHES[fn] = any(_reaches_placeholder(c) for c in _callees(fn))
    return known


def _tree(fn, seen: dict) -> None:
    if fn in seen:
        return
    seen[fn] = None
    for c in _callees(fn):
        _tree(c, seen)


def _digest(root, kernel) -> str | None:
    """SHA-256 (12 hex) of the sources of every compiled function involved; None when
    one cannot be read."""
    seen: dict = {}
    _tree(root, seen)
    for name in ("value", "slope", "curvature"):
        _tree(getattr(kernel, name), seen)
    h = hashlib.sha256()
    for name in ("value", "slope", "curvature"):  # two kernels of one module differ by their functions
        f = getattr(kernel, name).py_func
        h.update(f"{f.__module__}.{f.__qualname__}\0".encode())
    for path in sorted({f.py_func.__code__.co_filename for f in seen if f not in PLACEHOLDERS}):
        try:
            with open(path, "rb") as fh:
                h.update(path.encode() + b"\0" + fh.read() + b"\0")
        except OSError:
            return None
    return h.hexdigest()[:12]


def _copy(fn, kernel, tag: str, cache: bool, copies: dict):
    done = copies.get(fn)
    if done is not None:
        return done
    py = fn.py_func
    namespace = dict(py.__globals__)
    for name in _global_names(py.__code__):
        obj = namespace.get(name)
        if not isinstance(obj, CPUDispatcher):
            continue
        if obj in PLACEHOLDERS:
            namespace[name] = getattr(kernel, PLACEHOLDERS[obj])
        elif _reaches_placeholder(obj):
            namespace[name] = _copy(obj, kernel, tag, cache, copies)
    clone = types.FunctionType(py.__code__, namespace, py.__name__, py.__defaults__, py.__closure__)
    clone.__kwdefaults__ = py.__kwdefaults__
    clone.__qualname__ = f"{py.__qualname__}__{tag}"
    clone.__doc__ = py.__doc__
    options = {k: v for k, v in fn.targetoptions.items() if k != "nopython"}
    try:
        out = njit(cache=cache, **options)(clone)
    except RuntimeError:  # numba finds no cache locator for the source: compile per process
        out = njit(**options)(clone)
    copies[fn] = out
    return out


def specialise(root, kernel):
    """``root`` (a numba-compiled function) with the activation placeholders replaced by
    ``kernel``'s compiled functions (see the module docstring). Memoised: the same
    (root, kernel) gives the same compiled function. A root that reaches no placeholder is
    returned as it is."""
    if not isinstance(root, CPUDispatcher):
        raise TypeError(f"specialise: root expected a numba-compiled function, got {type(root).__name__}")
    for name in ("value", "slope", "curvature"):
        if not isinstance(getattr(kernel, name, None), CPUDispatcher):
            raise TypeError(f"specialise: kernel expected an ActivationKernel, got {type(kernel).__name__}")
    key = (root, kernel)
    with _LOCK:
        out = _SPECIALISED.get(key)
        if out is None:
            if not _reaches_placeholder(root):
                out = root
            else:
                digest = _digest(root, kernel)
                label = re.sub(r"\W", "_", kernel.value.py_func.__module__.rsplit(".", 1)[-1])
                tag = f"{label}_{digest or 'nocache'}"
                out = _copy(root, kernel, tag, digest is not None, {})
            _SPECIALISED[key] = out
    return out
