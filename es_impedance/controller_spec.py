"""ControllerSpec: a serialisable description of the Cartesian ES controller that runs
(robot, tool frame, goal, sample rate, optional terms, limits), so that what is certified
is what runs.

    spec = ControllerSpec(robot="yumi_right", goal_position=(0.35, -0.2, 0.3), rate=250.0)
    ctrl = spec.build(policy)                       # a CartesianESController
    ControllerSpec.from_dict(spec.to_dict()) == spec  # JSON round trip

``verify.certify_controller(policy, spec=spec)`` certifies the controller ``spec.build``
makes, and records ``spec.to_dict()`` in the certificate; ``es-impedance yumi`` builds its
controller from a spec and accepts an existing certificate only when the recorded spec and
the policy file's SHA-256 match.

Units: m (goal_position), rotation matrix (goal_rotation, row-major 3x3), Hz (rate),
N m/rad (rot_stiffness, posture stiffness), N m s/rad (rot_damping, joint_damping),
rad (joint-limit margin), N m (torque limits).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .exceptions import InvalidInputError

__all__ = ["ControllerSpec", "SPEC_VERSION"]

SPEC_VERSION = 1


def _tuple(value, name: str, shape: tuple[int, ...] | None = None):
    if value is None:
        return None
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected numbers, got {value!r}") from None
    if shape is not None and a.shape != shape:
        raise InvalidInputError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInputError(f"{name}: expected finite values, got {value!r}")
    return a.item() if a.ndim == 0 else tuple(map(tuple, a)) if a.ndim == 2 else tuple(float(v) for v in a)


def _positive(value, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or float(value) <= 0:
        raise InvalidInputError(f"{name}: expected a finite number > 0 ({unit}), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ControllerSpec:
    """What runs: everything CartesianESController(load_robot(robot), policy, ...) needs
    besides the policy.

    Attributes:
        robot: robot name (``es.load_robot``), a RobotSpec, or a RobotSpec dict.
        tool_frame: tool frame name (None: the robot's default).
        goal_position: goal tool position p* (m, base frame); None: the tool at home.
        goal_rotation: goal rotation R* (3x3); None: the tool's at home.
        rate: controller sample rate (Hz).
        rot_stiffness, rot_damping, joint_damping, gravity_compensation: the law's settings
            (see CartesianESController; rot_damping None: the default from the inertia).
        posture: None or {"stiffness", "q_ref" (None: home), "projected"}.
        joint_limits: None or {"margin" (rad), "stiffness" (N m/rad)}.
        torque_limits: None, "robot" or ((lower,) * nq, (upper,) * nq) (N m).
        options: further CartesianESController keyword arguments (JSON types only).
    """

    robot: Any = "yumi_right"
    tool_frame: str | None = None
    goal_position: tuple | None = None
    goal_rotation: tuple | None = None
    rate: float = 1000.0
    rot_stiffness: float = 4.0
    rot_damping: Any = None
    joint_damping: Any = 0.1
    gravity_compensation: bool = True
    posture: dict | None = None
    joint_limits: dict | None = None
    torque_limits: Any = None
    options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        r = self.robot
        if hasattr(r, "to_dict") and not isinstance(r, dict):
            r = r.to_dict()
        if not isinstance(r, (str, dict)):
            raise InvalidInputError(f"robot: expected a robot name, a RobotSpec or its dict, got {type(r).__name__}")
        object.__setattr__(self, "robot", r if isinstance(r, str) else json.loads(json.dumps(r, sort_keys=True)))
        if self.tool_frame is not None and not isinstance(self.tool_frame, str):
            raise InvalidInputError(f"tool_frame: expected a frame name or None, got {self.tool_frame!r}")
        object.__setattr__(self, "goal_position", _tuple(self.goal_position, "goal_position", (3,)))
        object.__setattr__(self, "goal_rotation", _tuple(self.goal_rotation, "goal_rotation", (3, 3)))
        if self.goal_rotation is not None:
            R = np.asarray(self.goal_rotation)
            if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
                raise InvalidInputError(f"goal_rotation: expected a rotation matrix, got {R.tolist()}")
        object.__setattr__(self, "rate", _positive(self.rate, "rate", "Hz"))
        object.__setattr__(self, "rot_stiffness", _positive(self.rot_stiffness, "rot_stiffness", "N m/rad"))
        object.__setattr__(self, "rot_damping", _tuple(self.rot_damping, "rot_damping"))
        object.__setattr__(self, "joint_damping", _tuple(self.joint_damping, "joint_damping"))
        if not isinstance(self.gravity_compensation, (bool, np.bool_)):
            raise InvalidInputError(f"gravity_compensation: expected a bool, got {self.gravity_compensation!r}")
        if self.posture is not None:
            p = dict(self.posture)
            unknown = set(p) - {"stiffness", "q_ref", "projected"}
            if unknown:
                raise InvalidInputError(f"posture: unknown keys {sorted(unknown)} (known: stiffness, q_ref, projected)")
            object.__setattr__(self, "posture", {"stiffness": _tuple(p.get("stiffness", 1.0), "posture.stiffness"),
                                                 "q_ref": _tuple(p.get("q_ref"), "posture.q_ref"),
                                                 "projected": bool(p.get("projected", False))})
        if self.joint_limits is not None:
            j = dict(self.joint_limits)
            unknown = set(j) - {"margin", "stiffness"}
            if unknown:
                raise InvalidInputError(f"joint_limits: unknown keys {sorted(unknown)} (known: margin, stiffness)")
            object.__setattr__(self, "joint_limits", {"margin": _positive(j.get("margin", 0.1), "joint_limits.margin", "rad"),
                                                      "stiffness": _positive(j.get("stiffness", 10.0),
                                                                             "joint_limits.stiffness", "N m/rad")})
        tl = self.torque_limits
        if tl is not None and tl != "robot":
            try:
                lo, hi = tl
            except (TypeError, ValueError):
                raise InvalidInputError(f"torque_limits: expected None, 'robot' or (lower, upper), got {tl!r}") from None
            object.__setattr__(self, "torque_limits", (_tuple(lo, "torque_limits.lower"), _tuple(hi, "torque_limits.upper")))
        if not isinstance(self.options, dict):
            raise InvalidInputError(f"options: expected a dict, got {type(self.options).__name__}")
        try:
            opts = json.loads(json.dumps(self.options, sort_keys=True, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"options: expected JSON types only ({exc})") from None
        object.__setattr__(self, "options", opts)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """Plain JSON types (lists for tuples); ``from_dict`` inverts it exactly."""
        d = json.loads(json.dumps(asdict(self)))
        d["version"] = SPEC_VERSION
        return d

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerSpec":
        if not isinstance(data, dict):
            raise InvalidInputError(f"spec: expected a dict from ControllerSpec.to_dict(), got {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names - {"version"}
        if unknown:
            raise InvalidInputError(f"spec: unknown keys {sorted(unknown)}")
        return cls(**{k: v for k, v in data.items() if k in names})

    @classmethod
    def from_json(cls, text: str) -> "ControllerSpec":
        try:
            return cls.from_dict(json.loads(text))
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"spec: not JSON ({exc})") from None

    # ------------------------------------------------------------------ building
    def robot_model(self):
        """A fresh RobotModel (``es.load_robot``)."""
        from .robots import load_robot

        r = self.robot
        if isinstance(r, dict):
            from . import robots

            if not hasattr(robots, "RobotSpec"):
                raise InvalidInputError("robot: a RobotSpec dict needs es_impedance.robots.RobotSpec")
            r = robots.RobotSpec.from_dict(r)
        if self.tool_frame is not None:
            try:
                return load_robot(r, tool_frame=self.tool_frame)
            except TypeError:
                raise InvalidInputError(f"tool_frame: this robot loader cannot select a tool frame "
                                        f"({self.tool_frame!r})") from None
        return load_robot(r)

    def build(self, policy, robot=None):
        """The CartesianESController this spec describes, with ``policy`` (dim 3).
        ``robot``: an already loaded RobotModel of this spec's robot (saves a load)."""
        from .cartesian import CartesianESController
        from .control_terms import JointLimitTerm, PostureTerm

        rob = self.robot_model() if robot is None else robot
        if self.goal_position is None or self.goal_rotation is None:
            p_home, R_home = rob.forward_kinematics(rob.q_home)
        p = p_home if self.goal_position is None else np.asarray(self.goal_position)
        R = R_home if self.goal_rotation is None else np.asarray(self.goal_rotation)
        posture = None
        if self.posture is not None:
            posture = PostureTerm(np.asarray(self.posture["stiffness"]),
                                  None if self.posture["q_ref"] is None else np.asarray(self.posture["q_ref"]),
                                  self.posture["projected"])
        limits = None if self.joint_limits is None else JointLimitTerm(**self.joint_limits)
        tl = self.torque_limits
        if tl is not None and tl != "robot":
            tl = (np.asarray(tl[0]), np.asarray(tl[1]))
        kwargs = dict(rot_stiffness=self.rot_stiffness, joint_damping=np.asarray(self.joint_damping),
                      posture=posture, joint_limits=limits, torque_limits=tl, goal=(p, R),
                      gravity_compensation=bool(self.gravity_compensation))
        if self.rot_damping is not None:
            kwargs["rot_damping"] = np.asarray(self.rot_damping)
        kwargs.update(self.options)
        return CartesianESController(rob, policy, **kwargs)

    @property
    def robot_name(self) -> str:
        return self.robot if isinstance(self.robot, str) else str(self.robot.get("name", "custom"))
