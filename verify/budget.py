"""Search budgets (named fields only) and the stated search domain of a certificate.

Domain: the falsifier covers the ball |x| <= workspace (m, error to the goal) and the
speeds |v| <= max_speed (m/s). The defaults cover a 7-DOF arm's reach (about 1.5 m: the
largest error between two reachable tool positions) and the speed range the checks have
always probed; ``robot=`` replaces the workspace by that arm's reach (:func:`arm_reach`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

__all__ = ["Budget", "BUDGETS", "Domain", "DEFAULT_WORKSPACE", "DEFAULT_MAX_SPEED", "arm_reach", "resolve_budget"]

#: m: about a 7-DOF arm's reach (largest error between two reachable tool positions)
DEFAULT_WORKSPACE = 1.5
#: m/s: the speed range the action-structure and passivity searches probe
DEFAULT_MAX_SPEED = 1.0e4

_COUNTS_FIXED = ("batch", "trajectories", "steps", "refine_steps", "bisections", "duration", "convergence_duration")


@dataclass(frozen=True, kw_only=True)
class Budget:
    """Evaluations per check (each hypothesis example evaluates a batch of states).

    Policy checks: hypothesis examples per check (convexity .. activation), ledger runs,
    batch size, trajectories and steps of the passivity ledger. Falsifier: ``cover``
    states covering the domain per covered check, ``refine`` local searches from the worst
    covering samples with ``refine_steps`` iterations each, ``continuity`` segments of the
    C^1 check bisected ``bisections`` times. Controller: ``controller_examples``
    hypothesis examples of the pointwise check, ``runs`` closed-loop ledger runs of
    ``duration`` s, free motion for ``convergence_duration`` s.
    """

    convexity: int = 100
    minimum_at_goal: int = 60
    damping_positive_definite: int = 60
    action_structure: int = 60
    radial_unboundedness: int = 40
    passivity: int = 60
    ledger: int = 8
    activation: int = 40
    batch: int = 64
    trajectories: int = 6
    steps: int = 100
    cover: int = 24000
    refine: int = 8
    refine_steps: int = 40
    continuity: int = 4096
    bisections: int = 36
    controller_examples: int = 40
    runs: int = 4
    duration: float = 1.0
    convergence_duration: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("duration", "convergence_duration"):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                    raise ValueError(f"Budget.{f.name}: expected a finite number > 0 (s), got {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"Budget.{f.name}: expected an integer >= 0, got {v!r}")

    def scaled(self, factor: float) -> "Budget":
        """Every example count multiplied by ``factor`` (at least 1); sizes kept."""
        counts = {f.name: max(1, int(round(getattr(self, f.name) * factor))) for f in fields(self)
                  if f.name not in _COUNTS_FIXED}
        return replace(self, **counts)

    def to_dict(self) -> dict:
        return asdict(self)


BUDGETS: dict[str, Budget] = {
    "quick": Budget(convexity=8, minimum_at_goal=6, damping_positive_definite=6, action_structure=6,
                    radial_unboundedness=5, passivity=6, ledger=1, activation=5, batch=32, trajectories=4,
                    steps=60, cover=4000, refine=4, refine_steps=20, continuity=1024, bisections=30,
                    controller_examples=12, runs=2, duration=0.6, convergence_duration=2.5),
    "default": Budget(),
    "thorough": Budget().scaled(10.0),
}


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
    """The stated search domain: |x| <= workspace (m), |v| <= max_speed (m/s)."""

    workspace: float = DEFAULT_WORKSPACE
    max_speed: float = DEFAULT_MAX_SPEED
    source: str = "default"

    def __post_init__(self) -> None:
        for label, v in (("workspace", self.workspace), ("max_speed", self.max_speed)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v <= 0:
                unit = "m" if label == "workspace" else "m/s"
                raise ValueError(f"{label}: expected a finite number > 0 ({unit}), got {v!r}")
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
