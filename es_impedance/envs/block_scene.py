"""The block task's scene: :class:`Block2DConfig` (every number of the task), the named
starts and slot walls, the MJCF text of the scene (:func:`block2d_xml`) and the parsing of
starts (:func:`start_position`). The task, its numbers and their sources are described in
:mod:`es_impedance.envs.block2d`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .._validation import require_positive_number
from ..exceptions import InvalidInputError
from .rewards import ShapedReward
from .task_block2d import HORIZON

__all__ = [
    "BLOCK_STARTS", "BLOCK_WALLS", "JOINT_HIGH", "JOINT_LOW", "REWARD_DISTANCES", "Block2DConfig", "block2d_xml",
    "start_position", "wall_boxes",
]

#: Named starts (block-centre positions, m): the reference start and the code's others.
BLOCK_STARTS: dict[str, tuple[float, float]] = {
    "default": (0.4, -0.7),
    "upper_left": (0.1, 0.2),
    "right": (0.9, -0.3),
}

#: Slot walls: name -> (centre (x, y), half-size (x, y)) in m.
BLOCK_WALLS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "upper": ((0.4, 0.05), (0.05, 0.1)),
    "lower": ((0.4, -0.25), (0.05, 0.1)),
    "back": ((0.5, -0.10), (0.05, 0.25)),
}

#: the distances the reward's position term can use (:attr:`Block2DConfig.reward_distance`)
REWARD_DISTANCES = ("euclidean", "geodesic")

JOINT_LOW = np.array([0.0, -1.0])  # slide-joint ranges (block centre, m)
JOINT_HIGH = np.array([1.0, 0.5])
MAX_START_NOISE = 1.0  # m: start_noise beyond the scene's size only clips starts to its border


@dataclass(frozen=True)
class Block2DConfig:
    """Every number of the block task (SI units). Defaults are the reference facts.

    start: block-centre start (x, y) in m, a name of :data:`BLOCK_STARTS`, or several
    (comma-separated names or a sequence of names/positions; stored as a tuple of pairs).
    start_noise: sigma (m) of the per-axis Gaussian around the start (0: exact starts).
    goal: block-centre goal (m). horizon: T policy steps. frame_skip: physics steps per
    policy step. timestep: s. integrator: MuJoCo integrator name. force_limit: N per axis.
    block_half_size: m. block_mass: kg. joint_damping: N s/m. armature: kg.
    solver_iterations, margin (m): MuJoCo settings. reward: :class:`ShapedReward`.
    success_depth: insertion depth threshold (m, paper 0.025). success_distance: distance
    threshold of the code's criterion (m, 0.025). success_criterion: "depth" | "distance".
    reward_distance: the distance d in the reward's position term shape(d): "euclidean"
    (the paper: d = |e|) or "geodesic" (d = the length of the shortest path of the block
    centre to the goal around the walls, :mod:`es_impedance.envs.geodesic`; the success
    criteria and the observation do not change).
    """

    start: tuple[float, float] | str = "default"
    start_noise: float = 0.0
    goal: tuple[float, float] = (0.4, -0.1)
    horizon: int = HORIZON
    frame_skip: int = 1
    timestep: float = 0.01
    integrator: str = "RK4"
    force_limit: float = 5.0
    block_half_size: tuple[float, float, float] = (0.05, 0.048, 0.05)
    block_mass: float = 1.0
    joint_damping: float = 1.0
    armature: float = 0.04
    solver_iterations: int = 20
    margin: float = 0.002
    reward: ShapedReward = field(default_factory=lambda: ShapedReward(final_position=10.0))
    success_depth: float = 0.025
    success_distance: float = 0.025
    success_criterion: str = "depth"
    reward_distance: str = "euclidean"

    def __post_init__(self) -> None:
        starts = _start_set(self.start)
        object.__setattr__(self, "start", starts[0] if len(starts) == 1 else starts)
        require_positive_number(self.start_noise, "start_noise", allow_zero=True)
        if self.start_noise > MAX_START_NOISE:
            raise InvalidInputError(f"start_noise: expected a sigma of at most {MAX_START_NOISE} m (the block's "
                                    f"joint ranges span {np.ptp([JOINT_LOW, JOINT_HIGH], axis=0).tolist()} m: a wider "
                                    f"distribution only piles starts up at the border), got {self.start_noise!r}")
        object.__setattr__(self, "goal", _pair(self.goal, "goal"))
        for name in ("horizon", "frame_skip", "solver_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("timestep", "force_limit", "block_mass", "joint_damping", "success_depth", "success_distance"):
            require_positive_number(getattr(self, name), name)
        for name in ("armature", "margin"):
            require_positive_number(getattr(self, name), name, allow_zero=True)
        hs = tuple(float(h) for h in np.broadcast_to(np.asarray(self.block_half_size, dtype=float), (3,)))
        if not all(math.isfinite(h) and h > 0 for h in hs):
            raise InvalidInputError(f"block_half_size: expected 3 finite half-sizes > 0 (m), got {self.block_half_size!r}")
        object.__setattr__(self, "block_half_size", hs)
        if self.integrator not in ("RK4", "Euler", "implicit", "implicitfast"):
            raise InvalidInputError(f"integrator: expected 'RK4', 'Euler', 'implicit' or 'implicitfast', got {self.integrator!r}")
        if self.success_criterion not in ("depth", "distance"):
            raise InvalidInputError(f"success_criterion: expected 'depth' or 'distance', got {self.success_criterion!r}")
        if self.reward_distance not in REWARD_DISTANCES:
            raise InvalidInputError(f"reward_distance: expected one of {list(REWARD_DISTANCES)}, got {self.reward_distance!r}")
        if not isinstance(self.reward, ShapedReward):
            raise InvalidInputError(f"reward: expected a ShapedReward, got {type(self.reward).__name__}")

    @property
    def start_set(self) -> tuple[tuple[float, float], ...]:
        """The configured starts (one or more block-centre positions, m)."""
        return (self.start,) if isinstance(self.start[0], float) else self.start

    def to_dict(self) -> dict:
        d = asdict(self)
        d["start"] = [list(p) for p in self.start_set] if len(self.start_set) > 1 else list(self.start)
        d["goal"] = list(self.goal)
        d["block_half_size"] = list(self.block_half_size)
        return d


def wall_boxes(config: Block2DConfig, slack: float = 0.0) -> np.ndarray:
    """(3, 2, 2) the walls in the plane of the block centre: box k is (low, high) corner (m)
    of the centres at which the block would overlap wall k (the wall grown by the block's
    half-sizes), shrunk by ``slack`` (m) on every side."""
    half = np.asarray(config.block_half_size[:2])
    return np.array([[np.subtract(c, np.add(h, half) - slack), np.add(c, np.add(h, half) - slack)]
                     for c, h in BLOCK_WALLS.values()])


def block2d_xml(config: Block2DConfig) -> str:
    """The MJCF text of the scene for ``config``."""
    c = config
    hx, hy, hz = c.block_half_size
    walls = "\n".join(
        f'    <geom name="wall_{name}" type="box" pos="{cx!r} {cy!r} 0" size="{sx!r} {sy!r} {hz!r}" rgba="0.5 0.5 0.55 1"/>'
        for name, ((cx, cy), (sx, sy)) in BLOCK_WALLS.items()
    )
    lim = c.force_limit
    return f"""<mujoco model="block2d_insertion">
  <option timestep="{c.timestep!r}" integrator="{c.integrator}" gravity="0 0 0" iterations="{c.solver_iterations}"/>
  <default>
    <joint damping="{c.joint_damping!r}" armature="{c.armature!r}" limited="true"/>
    <geom condim="1" margin="0" friction="0 0 0"/>
  </default>
  <worldbody>
{walls}
    <body name="block" pos="0 0 0">
      <joint name="slide_x" type="slide" axis="1 0 0" range="0 1"/>
      <joint name="slide_y" type="slide" axis="0 1 0" range="-1 0.5"/>
      <geom name="block" type="box" size="{hx!r} {hy!r} {hz!r}" mass="{c.block_mass!r}" margin="{c.margin!r}" rgba="0.2 0.4 0.8 1"/>
    </body>
    <site name="goal" pos="{c.goal[0]!r} {c.goal[1]!r} {hz!r}" size="0.008" rgba="0.9 0.1 0.1 1"/>
    <!-- backdrop for rendering only: no contacts (contype = conaffinity = 0) -->
    <geom name="backdrop" type="plane" pos="0.5 -0.25 {-hz!r}" size="1.2 1.2 0.01" contype="0" conaffinity="0" rgba="0.92 0.92 0.88 1"/>
  </worldbody>
  <actuator>
    <motor name="force_x" joint="slide_x" gear="1" ctrllimited="true" ctrlrange="{-lim!r} {lim!r}"/>
    <motor name="force_y" joint="slide_y" gear="1" ctrllimited="true" ctrlrange="{-lim!r} {lim!r}"/>
  </actuator>
</mujoco>
"""


# ---------------------------------------------------------------------- helpers
def _pair(value, name) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a position (x, y) in m, got {value!r}") from None
    if arr.shape != (2,) or not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected a finite position (x, y) in m, got {value!r}")
    return float(arr[0]), float(arr[1])


def _start_set(start) -> tuple[tuple[float, float], ...]:
    """One or several starts: a name, "a,b,c", (x, y), or a sequence of names/positions."""
    if isinstance(start, str):
        names = [n.strip() for n in start.split(",")]
        if len(names) > 1 and not all(names):
            raise InvalidInputError(f"start: expected comma-separated names of {sorted(BLOCK_STARTS)}, got {start!r}")
        return tuple(start_position(n) for n in names)
    if isinstance(start, (list, tuple)) and start and all(isinstance(s, (str, list, tuple, np.ndarray)) for s in start):
        return tuple(start_position(s) for s in start)
    return (start_position(start),)


def start_position(start) -> tuple[float, float]:
    if isinstance(start, str):
        if start not in BLOCK_STARTS:
            raise InvalidInputError(f"start: expected (x, y) in m or one of {sorted(BLOCK_STARTS)}, got {start!r}")
        return BLOCK_STARTS[start]
    x, y = _pair(start, "start")
    if not (0.0 <= x <= 1.0 and -1.0 <= y <= 0.5):
        raise InvalidInputError(f"start: expected x in [0, 1] and y in [-1, 0.5] (the joint ranges, m), got ({x}, {y})")
    return x, y
