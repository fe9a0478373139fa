"""Registry of verify checks: each check is registered once with its name, the budget
field it scales with, its tolerance, what its margin means, whether it is a condition or a
diagnostic, and the function that runs it on a context.

    from verify.registry import register

    @register("controller", "tank_passivity", budget_key="runs", tolerance=1e-9,
              margin_meaning="... (J)", kind="condition", order=95)
    def check_tank_passivity(ctx) -> CheckResult: ...

Families: ``"policy"`` (ctx: :class:`PolicyContext`) and ``"controller"`` (ctx:
:class:`ControllerContext`). Extension by one file: a module ``verify/checks_<topic>.py``
is imported by :func:`checks` before the registry is read, so its ``@register`` calls take
effect without editing any other file. Seeds come from the check's name
(:func:`check_seed`), never from hand-numbered salts.
"""

from __future__ import annotations

import importlib
import pkgutil
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = ["CheckSpec", "register", "checks", "check_names", "check_seed", "PolicyContext", "ControllerContext"]

FAMILIES = ("policy", "controller")


@dataclass(frozen=True)
class CheckSpec:
    """One registered check."""

    family: str
    name: str
    function: Callable[[Any], Any]
    budget_key: str | None
    tolerance: float
    margin_meaning: str
    kind: str = "condition"
    order: int = 100


_REGISTRY: dict[str, dict[str, CheckSpec]] = {f: {} for f in FAMILIES}
_PLUGINS_LOADED = [False]


def register(family: str, name: str, *, budget_key: str | None = None, tolerance: float = 0.0,
             margin_meaning: str = "", kind: str = "condition", order: int = 100):
    """Decorator registering ``fn(ctx) -> CheckResult`` as check ``name`` of ``family``."""
    if family not in FAMILIES:
        raise ValueError(f"family: expected one of {FAMILIES}, got {family!r}")
    if kind not in ("condition", "diagnostic"):
        raise ValueError(f"kind: expected 'condition' or 'diagnostic', got {kind!r}")

    def deco(fn):
        old = _REGISTRY[family].get(name)
        if old is not None and old.function.__qualname__ != fn.__qualname__:
            raise ValueError(f"check {name!r} is already registered in family {family!r} by {old.function.__module__}")
        _REGISTRY[family][name] = CheckSpec(family, name, fn, budget_key, float(tolerance), margin_meaning, kind, int(order))
        return fn

    return deco


def _load_plugins() -> None:
    if _PLUGINS_LOADED[0]:
        return
    _PLUGINS_LOADED[0] = True
    import verify

    for mod in pkgutil.iter_modules(verify.__path__):
        if mod.name.startswith("checks_"):
            importlib.import_module(f"verify.{mod.name}")


def checks(family: str) -> list[CheckSpec]:
    """Registered checks of ``family`` in report order (plugins imported first)."""
    if family == "controller":
        from . import controller  # noqa: F401 - registers the built-in controller checks
    else:
        from . import certificate  # noqa: F401 - registers the built-in policy checks
    _load_plugins()
    return sorted(_REGISTRY[family].values(), key=lambda c: (c.order, c.name))


def check_names(family: str) -> tuple[str, ...]:
    return tuple(c.name for c in checks(family))


def check_seed(seed: int, name: str) -> int:
    """Seed of check ``name`` derived from the certificate seed and the name (CRC32)."""
    return zlib.crc32(f"{name}:{int(seed)}".encode()) % (2**32)


@dataclass
class PolicyContext:
    """What a policy check receives: the policy (only evaluated), the seed, the budget,
    the units (length_scale m, velocity_scale m/s) and the stated search domain."""

    policy: Any
    seed: int
    budget: Any
    length_scale: float
    velocity_scale: float
    domain: Any
    results: dict = field(default_factory=dict)

    def seed_for(self, name: str) -> int:
        return check_seed(self.seed, name)

    def rng(self, name: str) -> np.random.Generator:
        return np.random.default_rng(self.seed_for(name))


@dataclass
class ControllerContext:
    """What a controller check receives: the controller (never modified; copy to probe),
    the sample rate (Hz), the seed, the budget and the results of checks already run."""

    controller: Any
    rate: float
    seed: int
    budget: Any
    results: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    def seed_for(self, name: str) -> int:
        return check_seed(self.seed, name)

    def rng(self, name: str) -> np.random.Generator:
        return np.random.default_rng(self.seed_for(name))
