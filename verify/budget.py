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

__all__ = ["Budget", "BUDGETS", "Domain", "DEFAULT_WORKSPACE", "DEFAULT_MAX_SPEED", "DOMAIN_LIMITS", "arm_reach",
           "resolve_budget"]

#: m: about a 7-DOF arm's reach (largest error between two reachable tool positions)
DEFAULT_WORKSPACE = 1.5
#: m/s: the speed range the action-structure and passivity searches probe
DEFAULT_MAX_SPEED = 1.0e4
#: accepted range of the stated domain (m and m/s): below 1e-9 the searches' relative
#: stencils and tolerances underflow into rounding, above 1e12 squares of the states
#: overflow the energies; a domain outside is refused, never searched
DOMAIN_LIMITS = (1e-9, 1e12)

_COUNTS_FIXED = ("batch", "trajectories", "steps", "refine_steps", "bisections", "duration", "convergence_duration",
                 "rate_starts")


@dataclass(frozen=True, kw_only=True)
class Budget:
    """Evaluations per check (each hypothesis example evaluates a batch of states).

    Policy checks: hypothesis examples per check (convexity .. activation), ledger runs,
    batch size, trajectories and steps of the passivity ledger. Domain falsifier
    (verify.falsifier): ``cover`` samples covering the domain for convexity and the
    ``cover_*`` counts for the other searched conditions, ``refine`` local searches from the
    worst covering samples plus ``restarts`` from random samples, ``refine_steps``
    iterations each, ``continuity`` segments of the C^1 check, the ``suspects`` most
    suspicious of them bisected ``bisections`` times. Controller: ``controller_examples``
    hypothesis examples of the pointwise check, ``runs`` closed-loop ledger runs of
    ``duration`` s, free motion for ``convergence_duration`` s, ``rate_starts`` perturbed
    starts per sample rate of the discrete-time scan.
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
    cover: int = 24000  # convexity: covering samples (position, direction, stencil length)
    cover_minimum: int = 24000  # minimum_at_goal: covering positions (V_d > 0 off the goal)
    cover_damping: int = 65536  # damping_positive_definite: covering velocities (a 1 deg cone: 99 %)
    cover_action: int = 24000  # action_structure: covering (x, v) pairs (u = -grad V_d - D v)
    cover_passivity: int = 24000  # passivity: covering (x, v) pairs of the pointwise power inequality
    refine: int = 8
    restarts: int = 4  # every domain search (falsifier): local searches from random starts
    refine_steps: int = 40
    continuity: int = 16384  # gradient_continuity: covering segments
    suspects: int = 128  # gradient_continuity: segments bisected (the largest gradient change per length)
    bisections: int = 36
    controller_examples: int = 40
    runs: int = 4
    duration: float = 1.0
    convergence_duration: float = 3.0
    rate_starts: int = 3  # discrete_time: perturbed starts per sample rate of the rate scan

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
                    steps=60, cover=4000, cover_minimum=4000, cover_damping=8192, cover_action=4000,
                    cover_passivity=4000, refine=4, restarts=2, refine_steps=20, continuity=2048, suspects=64,
                    bisections=30, controller_examples=12, runs=2, duration=0.6, convergence_duration=2.5,
                    rate_starts=2),
    "default": Budget(),
    "thorough": replace(Budget().scaled(10.0), rate_starts=8),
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
