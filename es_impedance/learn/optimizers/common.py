"""Input checks and state helpers shared by the built-in optimisers (CEM, CMA-ES).

Not an optimiser itself: importing it registers nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ...exceptions import InvalidInputError

__all__ = ["parameter_vector", "accept_mask", "check_float", "jsonable_state", "config_from_dict"]


def parameter_vector(value, name) -> np.ndarray:
    """``value`` as a non-empty finite float64 vector (n,); InvalidInputError naming ``name``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a vector of real numbers, got {type(value).__name__}") from None
    if arr.ndim != 1 or arr.size == 0 or not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected a non-empty finite vector (n,), got shape {arr.shape}")
    return arr


def accept_mask(value, n) -> np.ndarray:
    """The result of an ``accept`` screen: a bool mask of shape (n,), else InvalidInputError."""
    arr = np.asarray(value)
    if arr.shape != (n,) or arr.dtype != np.bool_:
        raise InvalidInputError(f"accept: expected a callable returning a bool mask of shape ({n},), got {arr.dtype} {arr.shape}")
    return arr


def check_float(value, name, positive) -> None:
    """A finite real number >= 0 (> 0 when ``positive``), never a bool; else InvalidInputError."""
    ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        raise InvalidInputError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {value!r}")


def jsonable_state(state):
    """A numpy bit generator's state with numpy integers as Python ints (JSON-safe)."""
    if isinstance(state, dict):
        return {k: jsonable_state(v) for k, v in state.items()}
    if isinstance(state, np.integer):
        return int(state)
    return state


def config_from_dict(cls, d):
    """``cls(**d)`` for a dataclass config read back from JSON (a run's saved settings);
    InvalidInputError naming the class and the fields it does not have."""
    known = set(cls.__dataclass_fields__)
    if not isinstance(d, dict) or set(d) - known:
        unknown = sorted(set(d) - known) if isinstance(d, dict) else d
        raise InvalidInputError(f"{cls.__name__}: unexpected fields {unknown}")
    return cls(**d)
