"""Input checks shared by the demonstration modules: each returns the checked value in the
type the maths needs (float64 arrays, floats, ints) or raises InvalidInputError naming the
argument, what was expected (with its unit) and what was received.

* :func:`checked_array`: real, finite values as a float64 array (any shape).
* :func:`positive_number`: a finite real number > 0 in ``unit``, as float.
* :func:`count_at_least`: an integer (not a bool) >= ``minimum``, as int.
* :func:`time_stamps`: a 1-D array of at least 3 strictly increasing time stamps (s).
"""

from __future__ import annotations

import math

import numpy as np

from ...exceptions import InvalidInputError

__all__ = ["checked_array", "positive_number", "count_at_least", "time_stamps"]


def checked_array(value, name: str) -> np.ndarray:
    if isinstance(value, (str, bytes)):
        raise InvalidInputError(f"{name}: expected an array of real numbers, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected an array of real numbers, got {type(value).__name__}") from None
    if arr.dtype.kind not in "fiu":
        raise InvalidInputError(f"{name}: expected real numbers, got an array of dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InvalidInputError(f"{name}: expected finite values, got {arr[bad]} at index {bad}")
    return arr


def positive_number(value, name: str, unit: str) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value <= 0:
        raise InvalidInputError(f"{name}: expected a finite number > 0 ({unit}), got {value!r}")
    return float(value)


def count_at_least(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def time_stamps(t, name: str = "t") -> np.ndarray:
    t = checked_array(t, name)
    if t.ndim != 1 or t.shape[0] < 3:
        raise InvalidInputError(f"{name}: expected a 1-D array of at least 3 time stamps (s), got shape {t.shape}")
    steps = np.diff(t)
    if not (steps > 0).all():
        k = int(np.argmax(~(steps > 0)))
        raise InvalidInputError(f"{name}: expected strictly increasing time stamps (s), got t[{k}] = {t[k]} "
                                f"followed by t[{k + 1}] = {t[k + 1]}")
    return t
