"""The registry of verify checks: the single source of what a certificate contains.

A check is registered once, with everything the certificate needs::

    from verify.registry import budget_field, register

    budget_field("my_examples", default=50, quick=5, doc="hypothesis examples of my_check")

    @register("policy", "my_check", kind="condition",
              proof_needs=("damping_d_min_positive",),   # structural facts it is proved from
              depends=(),                                # checks whose results it reads
              budget=("my_examples", "batch"),           # the Budget fields it uses
              tolerance=1e-9, margin_meaning="... (dimensionless)", order=65)
    def check_my_check(ctx) -> CheckResult: ...

Everything else is derived from it: the check names (``verify.CHECK_NAMES``,
``verify.controller.CONTROLLER_CHECK_NAMES``), which structural facts prove which check
(:func:`proof_needs`, ``verify.certificate.PROOF_NEEDS``), which checks another reads
(:func:`depends`), and the fields of :class:`verify.Budget` with their quick / default /
thorough values (:func:`budget_fields`).

Families: ``"policy"`` (ctx: :class:`PolicyContext`) and ``"controller"`` (ctx:
:class:`ControllerContext`). ``proof_needs`` None: never proved from the policy's
structural facts (a controller check sets its own evidence, a diagnostic none).

Where checks come from: every module ``verify/checks_<topic>.py`` (the built-in ones:
checks_policy, checks_controller, checks_tank) and every module named in the environment
variable ``VERIFY_PLUGINS`` (comma-separated import paths) is imported by
:func:`load_checks` before the registry is read; :func:`load_plugin` imports one more. So a
new check is ONE new module. This module imports none of its users.

Seeds come from the check's name (:func:`check_seed`), never from hand-numbered salts.
"""

from __future__ import annotations

import importlib
import math
import os
import pkgutil
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = ["CheckSpec", "BudgetField", "register", "unregister", "budget_field", "checks", "check_names",
           "check_seed", "proof_needs", "depends", "budget_fields", "load_checks", "load_plugin", "PolicyContext",
           "ControllerContext", "FAMILIES", "KINDS", "UNITS", "progress_line"]

FAMILIES = ("policy", "controller")
KINDS = ("condition", "diagnostic")
#: budget field units: "count" (evaluations, scaled by Budget.scaled), "size" (an integer
#: that is not scaled: batch sizes, steps, bisections), "seconds" (a duration, not scaled)
UNITS = ("count", "size", "seconds")
PLUGINS_VARIABLE = "VERIFY_PLUGINS"


@dataclass(frozen=True)
class BudgetField:
    """One field of :class:`verify.Budget`: its values in the three named budgets."""

    name: str
    default: float
    quick: float
    thorough: float
    unit: str
    doc: str


@dataclass(frozen=True)
class CheckSpec:
    """One registered check (see the module docstring)."""

    family: str
    name: str
    function: Callable[[Any], Any] = field(compare=False)
    kind: str = "condition"
    proof_needs: tuple[str, ...] | None = None
    depends: tuple[str, ...] = ()
    budget: tuple[str, ...] = ()
    tolerance: float = 0.0
    margin_meaning: str = ""
    order: int = 100
    module: str = ""


_CHECKS: dict[str, dict[str, CheckSpec]] = {f: {} for f in FAMILIES}
_BUDGET: dict[str, BudgetField] = {}
_LOADED = [False]


def _names(value, what: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str) or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"{what}: expected a sequence of names, got {value!r}")
    return tuple(value)


def budget_field(name: str, default, quick, thorough=None, *, unit: str = "count", doc: str = "") -> BudgetField:
    """Register a :class:`verify.Budget` field (``thorough`` default: 10 x ``default`` for a
    count, ``default`` otherwise). Registering the same name again is allowed only with the
    same values (two checks may share a field)."""
    if not isinstance(name, str) or not name.isidentifier() or name.startswith("_") or name in ("name",):
        raise ValueError(f"budget field: expected an identifier, got {name!r}")
    if unit not in UNITS:
        raise ValueError(f"budget field {name!r}: unit expected one of {UNITS}, got {unit!r}")
    if thorough is None:
        thorough = default * 10 if unit == "count" else default
    for label, v in (("default", default), ("quick", quick), ("thorough", thorough)):
        ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
              and (v > 0 if unit == "seconds" else (v >= 0 and float(v).is_integer())))
        if not ok:
            raise ValueError(f"budget field {name!r}: {label} expected {'a duration > 0' if unit == 'seconds' else 'an integer >= 0'}, got {v!r}")
    conv = float if unit == "seconds" else int
    spec = BudgetField(name, conv(default), conv(quick), conv(thorough), unit, doc)
    old = _BUDGET.get(name)
    if old is not None and old != spec:
        if (old.default, old.quick, old.thorough, old.unit) != (spec.default, spec.quick, spec.thorough, spec.unit):
            raise ValueError(f"budget field {name!r} is already registered with other values ({old})")
        return old
    _BUDGET[name] = spec
    return spec


def register(family: str, name: str, *, kind: str = "condition", proof_needs=None, depends=(), budget=(),
             tolerance: float = 0.0, margin_meaning: str = "", order: int = 100):
    """Decorator registering ``fn(ctx) -> CheckResult`` as check ``name`` of ``family``
    (see the module docstring for every argument)."""
    if family not in FAMILIES:
        raise ValueError(f"family: expected one of {FAMILIES}, got {family!r}")
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"name: expected an identifier, got {name!r}")
    needs = None if proof_needs is None else _names(proof_needs, "proof_needs")
    deps = _names(depends, "depends")
    fields_ = _names(budget, "budget")
    unknown = [f for f in fields_ if f not in _BUDGET]
    if unknown:
        raise ValueError(f"check {name!r}: budget fields {unknown} are not registered (call budget_field first)")

    def deco(fn):
        old = _CHECKS[family].get(name)
        if old is not None and (old.module, old.function.__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(f"check {name!r} is already registered in family {family!r} by {old.module}")
        _CHECKS[family][name] = CheckSpec(family, name, fn, kind, needs, deps, fields_, float(tolerance),
                                          margin_meaning, int(order), fn.__module__)
        return fn

    return deco


def unregister(family: str, name: str) -> None:
    """Remove check ``name`` (for plugins under test) and the budget fields that no other
    registered check uses: a plugin unloaded leaves no field behind that certificates made
    without it would lack (the reader compares every registered budget field)."""
    spec = _CHECKS[family].pop(name, None)
    if spec is None:
        return
    used = {f for checks_of in _CHECKS.values() for c in checks_of.values() for f in c.budget}
    for f in spec.budget:
        if f not in used:
            _BUDGET.pop(f, None)


def load_plugin(module: str):
    """Import ``module`` (an import path) so that its ``register`` calls take effect."""
    return importlib.import_module(module)


def load_checks() -> None:
    """Import the built-in check modules (``verify/checks_*.py``) and the plugins named in
    ``$VERIFY_PLUGINS`` (once)."""
    if _LOADED[0]:
        return
    _LOADED[0] = True
    package = __name__.rsplit(".", 1)[0]
    path = importlib.import_module(package).__path__
    for mod in sorted(pkgutil.iter_modules(path), key=lambda m: m.name):
        if mod.name.startswith("checks_"):
            importlib.import_module(f"{package}.{mod.name}")
    for name in filter(None, (p.strip() for p in os.environ.get(PLUGINS_VARIABLE, "").split(","))):
        load_plugin(name)


def checks(family: str) -> list[CheckSpec]:
    """Registered checks of ``family`` in report order."""
    if family not in FAMILIES:
        raise ValueError(f"family: expected one of {FAMILIES}, got {family!r}")
    load_checks()
    return sorted(_CHECKS[family].values(), key=lambda c: (c.order, c.name))


def check_names(family: str, kind: str | None = None) -> tuple[str, ...]:
    """Names of the registered checks of ``family`` (of one ``kind`` if given)."""
    return tuple(c.name for c in checks(family) if kind is None or c.kind == kind)


def proof_needs(family: str = "policy") -> dict[str, tuple[str, ...]]:
    """Check name -> the structural facts it is proved from (checks that can be proved)."""
    return {c.name: c.proof_needs for c in checks(family) if c.proof_needs is not None}


def depends(family: str) -> dict[str, tuple[str, ...]]:
    """Check name -> the checks whose results it reads (run when it is wanted)."""
    return {c.name: c.depends for c in checks(family) if c.depends}


def budget_fields() -> dict[str, BudgetField]:
    """Every registered Budget field, in registration order."""
    load_checks()
    return dict(_BUDGET)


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


def progress_line(family: str, index: int, total: int, name: str, status: str | None, elapsed: float,
                  seconds: float | None = None) -> str:
    """One progress line of a certification: "verify: policy 2/7 minimum_at_goal ..." as a
    check starts (``status`` None) and "verify: policy 2/7 minimum_at_goal PROVED in 1.2 s
    (3.4 s elapsed)" as it ends (``seconds`` the check's time, ``elapsed`` since the
    certification began, s)."""
    head = f"verify: {family} {index}/{total} {name}"
    if status is None:
        return f"{head} ... ({elapsed:.1f} s elapsed)"
    return f"{head} {status} in {0.0 if seconds is None else seconds:.1f} s ({elapsed:.1f} s elapsed)"
