"""Search budgets (named fields only) and the stated search domain of a certificate.

Domain: the falsifier covers the ball |x| <= workspace (m, error to the goal) and the
speeds |v| <= max_speed (m/s). The defaults cover a 7-DOF arm's reach (about 1.5 m: the
largest error between two reachable tool positions) and the speed range the checks have
always probed; ``robot=`` replaces the workspace by that arm's reach (:func:`arm_reach`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .registry import budget_field, budget_fields

__all__ = ["Budget", "BUDGETS", "PRESETS", "Domain", "DEFAULT_WORKSPACE", "DEFAULT_MAX_SPEED", "DOMAIN_LIMITS", "arm_reach",
           "resolve_budget"]

#: m: about a 7-DOF arm's reach (largest error between two reachable tool positions)
DEFAULT_WORKSPACE = 1.5
#: m/s: the speed range the action-structure and passivity searches probe
DEFAULT_MAX_SPEED = 1.0e4
#: accepted range of the stated domain (m and m/s): below 1e-9 the searches' relative
#: stencils and tolerances underflow into rounding, above 1e12 squares of the states
#: overflow the energies; a domain outside is refused, never searched
DOMAIN_LIMITS = (1e-9, 1e12)

# Fields shared by several checks (each check registers its own with its module).
budget_field("batch", 64, 32, unit="size", doc="states evaluated per hypothesis example")
budget_field("activation", 40, 5, doc="hypothesis examples of the activation's declarations (structural facts)")
budget_field("refine", 8, 4, doc="domain searches: local searches from the worst covering samples")
budget_field("restarts", 4, 2, doc="domain searches: local searches from random starts")
budget_field("refine_steps", 40, 20, unit="size", doc="domain searches: iterations of each local search")


class Budget:
    """Evaluations per check, as named fields only: the fields are those registered by the
    checks (verify.registry.budget_field; ``Budget.fields()`` lists them with their
    meaning), each defaulting to its "default" value.

        b = Budget(convexity=200)          # the default budget with one field changed
        b.replace(cover=0)                 # a copy with other fields changed
        b.scaled(10.0)                     # every count x 10 (sizes and durations kept)
        BUDGETS["quick"], BUDGETS["default"], BUDGETS["thorough"]

    Immutable; ValueError naming the field for an unknown field or a bad value (counts and
    sizes integers >= 0, durations finite > 0 s)."""

    __slots__ = ("_values",)

    def __init__(self, **values) -> None:
        known = budget_fields()
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"Budget: unknown field(s) {unknown}; known: {list(known)}")
        out = {}
        for name, spec in known.items():
            v = values.get(name, spec.default)
            if spec.unit == "seconds":
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                        or not math.isfinite(v) or v <= 0:
                    raise ValueError(f"Budget.{name}: expected a finite number > 0 (s), got {v!r}")
                v = float(v)
            else:
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                    raise ValueError(f"Budget.{name}: expected an integer >= 0, got {v!r}")
                v = int(v)
            out[name] = v
        object.__setattr__(self, "_values", out)

    @staticmethod
    def fields() -> dict:
        """Field name -> :class:`verify.registry.BudgetField` (values, unit, meaning)."""
        return budget_fields()

    @classmethod
    def preset(cls, which: str) -> "Budget":
        """The named budget "quick", "default" or "thorough" (from the registered values)."""
        if which not in PRESETS:
            raise ValueError(f"budget: expected one of {list(PRESETS)}, got {which!r}")
        return cls(**{n: getattr(f, which) for n, f in budget_fields().items()})

    def __getattr__(self, name: str):
        try:
            return object.__getattribute__(self, "_values")[name]
        except KeyError:
            raise AttributeError(f"Budget has no field {name!r}") from None

    def __setattr__(self, name, value):
        raise AttributeError("Budget is immutable: use budget.replace(...)")

    def replace(self, **changes) -> "Budget":
        """A copy with ``changes`` applied (validated)."""
        return Budget(**{**self._values, **changes})

    def scaled(self, factor: float) -> "Budget":
        """Every count multiplied by ``factor`` (at least 1); sizes and durations kept."""
        known = budget_fields()
        return self.replace(**{n: max(1, int(round(v * factor))) for n, v in self._values.items()
                               if known[n].unit == "count"})

    def to_dict(self) -> dict:
        return dict(self._values)

    def __eq__(self, other) -> bool:
        return isinstance(other, Budget) and self._values == other._values

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._values.items())))

    def __repr__(self) -> str:
        return "Budget(" + ", ".join(f"{k}={v!r}" for k, v in self._values.items()) + ")"


PRESETS = ("quick", "default", "thorough")


class _Presets(Mapping):
    """The named budgets, derived from the registered fields when read."""

    def __getitem__(self, key: str) -> Budget:
        if key not in PRESETS:
            raise KeyError(key)
        return Budget.preset(key)

    def __iter__(self):
        return iter(PRESETS)

    def __len__(self) -> int:
        return len(PRESETS)


BUDGETS: Mapping[str, Budget] = _Presets()


def resolve_budget(budget) -> tuple[str, Budget]:
    """(name, Budget) from a name in BUDGETS or a Budget; ValueError naming the argument."""
    if isinstance(budget, str):
        if budget not in BUDGETS:
            raise ValueError(f"budget: expected one of {sorted(BUDGETS)} or a Budget, got {budget!r}")
        return budget, BUDGETS[budget]
    if isinstance(budget, Budget):
        return "custom", budget
    raise ValueError(f"budget: expected one of {sorted(BUDGETS)} or a Budget, got {type(budget).__name__}")


@dataclass(frozen=True)
class Domain:
    """The stated search domain: |x| <= workspace (m), |v| <= max_speed (m/s), each in
    :data:`DOMAIN_LIMITS` (ValueError naming the argument otherwise)."""

    workspace: float = DEFAULT_WORKSPACE
    max_speed: float = DEFAULT_MAX_SPEED
    source: str = "default"

    def __post_init__(self) -> None:
        lo, hi = DOMAIN_LIMITS
        for label, v in (("workspace", self.workspace), ("max_speed", self.max_speed)):
            unit = "m" if label == "workspace" else "m/s"
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) \
                    or v <= 0:
                raise ValueError(f"{label}: expected a finite number > 0 ({unit}), got {v!r}")
            if not lo <= float(v) <= hi:
                raise ValueError(f"{label}: expected a number in [{lo:g}, {hi:g}] {unit} (a degenerate domain cannot "
                                 f"be searched), got {float(v)!r}")
        object.__setattr__(self, "workspace", float(self.workspace))
        object.__setattr__(self, "max_speed", float(self.max_speed))

    def describe(self) -> str:
        return f"|x| <= {self.workspace:.4g} m, |v| <= {self.max_speed:.4g} m/s"

    def to_dict(self) -> dict:
        return {"workspace_m": self.workspace, "max_speed_m_per_s": self.max_speed, "source": self.source}

    @classmethod
    def from_dict(cls, data: dict) -> "Domain":
        return cls(float(data["workspace_m"]), float(data["max_speed_m_per_s"]), str(data.get("source", "default")))


def arm_reach(robot) -> float:
    """Upper bound (m) on the distance between two reachable tool positions of ``robot``
    (a RobotModel): twice the sum of the link offsets after the first joint plus the tool
    frame's offset (every tool position lies within that sum of the first joint's origin)."""
    m = robot.pin_model
    total = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(2, m.njoints))
    fid = m.getFrameId(robot.tool_frame)
    total += float(np.linalg.norm(m.frames[fid].placement.translation))
    return 2.0 * total
