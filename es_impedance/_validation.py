"""Argument checks shared by the public surface. Each names the argument, what was
expected and what was received."""

from __future__ import annotations

import math
import numbers
from typing import Sequence

import numpy as np

from .exceptions import InvalidInputError


_REAL_KINDS = frozenset("fiu")


def _has_non_real(seq) -> bool:
    """A bool, complex, str or bytes anywhere in nested lists / tuples (numpy would
    upcast [1.0, True] to [1.0, 1.0] without a trace)."""
    for v in seq:
        if isinstance(v, (list, tuple)):
            if _has_non_real(v):
                return True
        elif isinstance(v, (bool, np.bool_, complex, np.complexfloating, str, bytes)):
            return True
    return False


def real_array(value, name: str) -> np.ndarray:
    """``value`` as float64, refusing what numpy would silently convert: complex numbers
    (the imaginary part dropped), strings ("1.5" parsed) and booleans (True -> 1.0)."""
    if isinstance(value, np.ndarray) and value.dtype == np.float64:
        return value
    if isinstance(value, (list, tuple)) and _has_non_real(value):
        raise InvalidInputError(f"{name}: expected real numbers, got {value!r}")
    raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    if raw.dtype.kind not in _REAL_KINDS and raw.dtype.kind != "O":
        kind = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}.get(raw.dtype.kind, str(raw.dtype))
        raise InvalidInputError(f"{name}: expected real numbers, got an array of {kind} (dtype {raw.dtype})")
    if raw.dtype.kind == "O" and any(isinstance(v, (bool, np.bool_, complex, str, bytes)) for v in raw.flat):
        raise InvalidInputError(f"{name}: expected real numbers, got {value!r}")
    try:
        return np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected an array of real numbers, got {type(value).__name__}") from None


def as_state(value, name: str, dim: int) -> np.ndarray:
    """float64 array of shape (..., dim) with finite entries (real numbers only: complex,
    string and boolean arrays are refused, see :func:`real_array`)."""
    try:
        arr = real_array(value, name)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):
            raise
        raise InvalidInputError(
            f"{name}: expected an array of shape (..., {dim}) of real numbers, got {type(value).__name__}"
        ) from None
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise InvalidInputError(f"{name}: expected shape (..., {dim}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidInputError(
            f"{name}: expected finite values, got {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return arr


def check_finite_output(arr: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(arr).all():
        from .exceptions import NonFiniteOutputError

        raise NonFiniteOutputError(
            f"{what}: the result is not finite (overflow from extreme parameter values "
            "or inputs); refusing to return it"
        )
    return arr


def integer_at_least(value, name: str, minimum: int, what: str | None = None) -> int:
    """An integer (not a bool) >= ``minimum``; ``what`` says in the message what it counts."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}" + (f" ({what})" if what else "")
                                + f", got {value!r}")
    return int(value)


def positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidInputError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


def hidden_sizes(value, name: str) -> tuple[int, ...]:
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = (value,)
    if not isinstance(value, Sequence) or len(value) == 0:
        raise InvalidInputError(
            f"{name}: expected a non-empty sequence of positive layer widths, got {value!r}"
        )
    return tuple(positive_int(v, f"{name}[{i}]") for i, v in enumerate(value))


def is_real_number(value) -> bool:
    """True for a real number: an int, a float, a numpy integer or floating scalar, a
    fractions.Fraction, or a 0-d real numpy array; False for a bool (True is not 1.0
    here), a string ("2" is not a number), bytes, a complex number and anything else."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in _REAL_KINDS


def real_number(value, name: str, unit: str | None = None) -> float:
    """``value`` as a float when it is a real number (:func:`is_real_number`; may be
    infinite or NaN: the caller bounds it), else InvalidInputError naming ``name``."""
    if not is_real_number(value):
        what = "a real number" + (f" ({unit})" if unit else "")
        raise InvalidInputError(f"{name}: expected {what}, got {type(value).__name__} {value!r}")
    return float(value)


def finite_real(value, name: str, unit: str | None = None, minimum: float | None = None,
                maximum: float | None = None) -> float:
    """A finite real number (:func:`real_number`) in [minimum, maximum] (either bound
    optional), as a float."""
    out = real_number(value, name, unit)
    if not math.isfinite(out) or (minimum is not None and out < minimum) or (maximum is not None and out > maximum):
        lo = "" if minimum is None else f" >= {minimum:g}"
        hi = "" if maximum is None else (" and" if lo else "") + f" <= {maximum:g}"
        raise InvalidInputError(f"{name}: expected a finite number{lo}{hi}" + (f" ({unit})" if unit else "")
                                + f", got {value!r}")
    return out


def positive_float(value, name: str, allow_zero: bool = False, unit: str | None = None) -> float:
    """A finite real number > 0 (>= 0 with ``allow_zero``) as a float; ``unit`` is named in
    the message. Real numbers only (:func:`is_real_number`): a bool, a string such as "5"
    or a complex number is refused, never converted."""
    bound = ">= 0" if allow_zero else "> 0"
    what = f"a finite number {bound}" + (f" ({unit})" if unit else "")
    if not is_real_number(value):
        raise InvalidInputError(f"{name}: expected {what}, got {type(value).__name__} {value!r}")
    out = float(value)
    if not math.isfinite(out) or out < 0.0 or (out == 0.0 and not allow_zero):
        raise InvalidInputError(f"{name}: expected {what}, got {value!r}")
    return out


def param_vector(theta, name: str, size: int, batched: bool = False) -> np.ndarray:
    """float64 parameter vector (size,) or, when batched, matrix (P, size) with P >= 1; finite."""
    try:
        arr = real_array(theta, name)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):
            raise
        raise InvalidInputError(f"{name}: expected an array of real numbers, got {type(theta).__name__}") from None
    if batched:
        if arr.ndim != 2 or arr.shape[1] != size:
            raise InvalidInputError(f"{name}: expected shape (P, {size}), got shape {arr.shape}")
        if arr.shape[0] == 0:
            raise InvalidInputError(f"{name}: expected at least one parameter vector (P >= 1), got shape {arr.shape}")
    elif arr.shape != (size,):
        raise InvalidInputError(f"{name}: expected shape ({size},), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidInputError(
            f"{name}: expected finite values, got {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return arr


def is_numeric(value) -> bool:
    """True when ``value`` is an array (or nested sequence, or scalar) of real numbers
    that converts to float64; complex, boolean and string values are not numeric here
    (see :func:`real_array`)."""
    try:
        real_array(value, "value")
    except (InvalidInputError, TypeError, ValueError):
        return False
    return True


def vector(value, name: str, n: int) -> np.ndarray:
    """Scalar or (n,) -> finite float64 (n,) (real numbers only, see :func:`real_array`)."""
    try:
        arr = np.broadcast_to(real_array(value, name), (n,)).copy()
    except InvalidInputError:
        raise
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a scalar or an array of shape ({n},), got {value!r}") from None
    if not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected finite values, got {arr}")
    return arr


def positive_vector(value, name: str, n: int) -> np.ndarray:
    arr = vector(value, name, n)
    if np.any(arr <= 0):
        raise InvalidInputError(f"{name}: expected values > 0, got {arr}")
    return arr


def nonneg_vector(value, name: str, n: int) -> np.ndarray:
    arr = vector(value, name, n)
    if np.any(arr < 0):
        raise InvalidInputError(f"{name}: expected values >= 0, got {arr}")
    return arr


def spd_matrix(value, name: str, n: int = 3, unit: str | None = None) -> np.ndarray:
    """Scalar > 0 (times identity) or a symmetric positive-definite (n, n) matrix, float64,
    symmetrised (asymmetry within np.allclose is rounding); ``unit`` is named in the message."""
    try:
        arr = real_array(value, name)
    except InvalidInputError:
        raise
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a scalar > 0 or an SPD ({n}, {n}) matrix, got {value!r}") from None
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    if (arr.shape != (n, n) or not np.isfinite(arr).all() or not np.allclose(arr, arr.T)
            or np.linalg.eigvalsh(arr).min() <= 0):
        raise InvalidInputError(
            f"{name}: expected a scalar > 0 or a symmetric positive-definite ({n}, {n}) matrix"
            f"{f' ({unit})' if unit else ''}, got {value!r}"
        )
    arr = np.asarray(arr, dtype=np.float64)
    return 0.5 * (arr + arr.T)


def require_positive_number(value, name: str, allow_zero: bool = False) -> None:
    """A real number (not a bool or a string), finite and > 0 (>= 0 with ``allow_zero``)."""
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        raise InvalidInputError(f"{name}: expected a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}")


def finite_vector(value, name: str, n: int) -> np.ndarray:
    """Exactly shape (n,), finite float64 (no broadcasting of scalars; real numbers only)."""
    try:
        arr = real_array(value, name)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):
            raise
        raise InvalidInputError(f"{name}: expected {n} real numbers, got {type(value).__name__}") from None
    if arr.shape != (n,):
        raise InvalidInputError(f"{name}: expected shape ({n},), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected finite values, got {arr.tolist()}")
    return arr
