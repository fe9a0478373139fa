"""RobotSpec: an arm described as data (which file, which joints, which tool frame, ...).

A :class:`RobotSpec` says everything :func:`es_impedance.load_robot` needs to turn a
URDF or MJCF file into a :class:`~es_impedance.robots.RobotModel`:

    file            the model file: a URDF (``.urdf``) or an MJCF (``.xml`` / ``.mjcf``)
                    path, or ``"package:NAME"`` for a file shipped in es_impedance/robots;
                    a relative path is relative to the working directory, or to the
                    ``.json`` file the spec was loaded from
    joints          the arm's joint names in chain order (root to tool); None: every
                    1-DOF joint on the path from the root to the tool frame. Any other
                    joint of the file (fingers, a second arm) is locked at 0 (or at its
                    limit nearest 0)
    tool_frame      an existing frame of the file (MJCF site or body, URDF link) that the
                    controller drives; None: the unique leaf of the kinematic chain
                    (a URDF's last link, e.g. tool0 after fixed joints; an MJCF leaf
                    body, or its one site); several leaves: an error listing them
    tool_pos/quat   an offset pose of the tool relative to ``tool_frame`` (m; unit
                    quaternion w, x, y, z); when not the identity the loader adds a frame
                    named ``<name>_tool`` to both MuJoCo and Pinocchio
    home            the home posture q_home (rad or m, chain order); None: the mid-range of
                    the joint limits when not singular, else a deterministic
                    well-conditioned posture (es_impedance.robots.home)
    torque_limit    |tau_i| <= torque_limit_i (N m; one number: every joint) when the file carries none (an MJCF
                    without a torque motor on a joint, a URDF without <limit effort>);
                    given, it replaces the file's
    velocity_limit  |qdot_i| <= velocity_limit_i (rad/s), likewise
    armature        rotor inertia added to diag(M) (kg m^2), likewise
    base_pos/quat   the pose of the robot's root in the world (m; unit quaternion w, x, y, z)
    name            the robot's name

The spec is a frozen (hashable) dataclass; ``to_dict`` / ``from_dict`` round-trip it
through JSON exactly. The built-in robots are specs too (:data:`BUILTIN_SPECS`).
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from ..exceptions import InvalidInputError

PACKAGE_PREFIX = "package:"
_IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
_ZERO3 = (0.0, 0.0, 0.0)


def _name(value, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InvalidInputError(f"{what}: expected a non-empty string, got {value!r}")
    return value


def _floats(value, what: str, n: int | None = None, *, positive: bool = False, nonneg: bool = False,
            per_joint: bool = False):
    """A tuple of finite floats (length n when given); with ``per_joint`` a single number
    stands for every joint."""
    if value is None:
        return None
    if isinstance(value, numbers.Real) and not isinstance(value, bool) and per_joint:
        # one number for every joint: n copies, or a 1-tuple the loader broadcasts
        value = (value,) * (n or 1)
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise InvalidInputError(f"{what}: expected a sequence of numbers, got {value!r}")
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) and type(v).__name__ != "bool_" for v in value):
        raise InvalidInputError(f"{what}: expected a sequence of real numbers (not strings or booleans), got {value!r}")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{what}: expected a sequence of numbers, got {value!r}") from None
    if n is not None and len(out) != n:
        raise InvalidInputError(f"{what}: expected {n} numbers, got {len(out)} ({value!r})")
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise InvalidInputError(f"{what}: expected finite values, got {v} at index {i}")
        if positive and not v > 0.0:
            raise InvalidInputError(f"{what}: expected values > 0, got {v} at index {i}")
        if nonneg and v < 0.0:
            raise InvalidInputError(f"{what}: expected values >= 0, got {v} at index {i}")
    return out


def _unit_quat(value, what: str) -> tuple[float, float, float, float]:
    q = _floats(value, what, 4)
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > 1e-9:
        raise InvalidInputError(f"{what}: expected a unit quaternion (w, x, y, z), got {value!r} (norm {norm:.12g})")
    return q


@dataclass(frozen=True)
class RobotSpec:
    """A fixed-base arm as data; see the module docstring for every field's meaning
    and unit. Validated on construction (InvalidInputError naming the field)."""

    name: str
    file: str
    joints: tuple[str, ...] | None = None
    tool_frame: str | None = None
    tool_pos: tuple[float, float, float] = _ZERO3
    tool_quat: tuple[float, float, float, float] = _IDENTITY_QUAT
    home: tuple[float, ...] | None = None
    torque_limit: tuple[float, ...] | None = None
    velocity_limit: tuple[float, ...] | None = None
    armature: tuple[float, ...] | None = None
    base_pos: tuple[float, float, float] = _ZERO3
    base_quat: tuple[float, float, float, float] = _IDENTITY_QUAT

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "name", _name(self.name, "name"))
        if isinstance(self.file, Path):
            set_(self, "file", str(self.file))
        set_(self, "file", _name(self.file, "file"))
        if self.joints is not None:
            if isinstance(self.joints, str) or not hasattr(self.joints, "__iter__"):
                raise InvalidInputError(f"joints: expected a sequence of joint names in chain order, got {self.joints!r}")
            joints = tuple(_name(j, f"joints[{i}]") for i, j in enumerate(self.joints))
            if len(joints) == 0:
                raise InvalidInputError("joints: expected at least one joint name, got an empty sequence")
            dup = sorted({j for j in joints if joints.count(j) > 1})
            if dup:
                raise InvalidInputError(f"joints: each joint may appear once, got {dup} more than once")
            set_(self, "joints", joints)
        if self.tool_frame is not None:
            set_(self, "tool_frame", _name(self.tool_frame, "tool_frame"))
        set_(self, "tool_pos", _floats(self.tool_pos, "tool_pos", 3))
        set_(self, "tool_quat", _unit_quat(self.tool_quat, "tool_quat"))
        set_(self, "base_pos", _floats(self.base_pos, "base_pos", 3))
        set_(self, "base_quat", _unit_quat(self.base_quat, "base_quat"))
        n = None if self.joints is None else len(self.joints)
        set_(self, "home", _floats(self.home, "home", n))
        set_(self, "torque_limit", _floats(self.torque_limit, "torque_limit", n, positive=True, per_joint=True))
        set_(self, "velocity_limit", _floats(self.velocity_limit, "velocity_limit", n, positive=True, per_joint=True))
        set_(self, "armature", _floats(self.armature, "armature", n, nonneg=True, per_joint=True))
        lengths = {f: len(getattr(self, f)) for f in ("home", "torque_limit", "velocity_limit", "armature")
                   if getattr(self, f) is not None and len(getattr(self, f)) > 1}
        if len(set(lengths.values())) > 1:
            raise InvalidInputError(f"home/torque_limit/velocity_limit/armature: expected one value per joint each, got lengths {lengths}")

    # ------------------------------------------------------------------ file
    @property
    def has_tool_offset(self) -> bool:
        return self.tool_pos != _ZERO3 or self.tool_quat != _IDENTITY_QUAT

    def path(self) -> Path:
        """The model file as a path (``package:NAME`` resolved to es_impedance/robots/NAME)."""
        if self.file.startswith(PACKAGE_PREFIX):
            return Path(str(resources.files(__package__).joinpath(self.file[len(PACKAGE_PREFIX):])))
        return Path(self.file).expanduser()

    def file_format(self) -> str:
        """"urdf" or "mjcf", from the file name (``.urdf``; ``.xml`` / ``.mjcf``), else from the
        root tag of the file (``<robot>`` or ``<mujoco>``)."""
        suffix = self.path().suffix.lower()
        if suffix == ".urdf":
            return "urdf"
        if suffix in (".xml", ".mjcf"):
            head = self.path().read_text(errors="replace")[:4096] if self.path().is_file() else ""
            return "urdf" if "<robot" in head and "<mujoco" not in head else "mjcf"
        raise InvalidInputError(
            f"file: expected a URDF (.urdf) or MJCF (.xml, .mjcf) file, got {self.file!r}"
        )

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (lists for tuples); ``RobotSpec.from_dict(spec.to_dict()) == spec``."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data) -> "RobotSpec":
        """Inverse of :meth:`to_dict`; unknown keys are an error (InvalidInputError)."""
        if not isinstance(data, dict):
            raise InvalidInputError(f"data: expected a dict of RobotSpec fields, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidInputError(f"data: unknown RobotSpec field(s) {unknown}; known: {sorted(known)}")
        missing = sorted({"name", "file"} - set(data))
        if missing:
            raise InvalidInputError(f"data: missing RobotSpec field(s) {missing}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "RobotSpec":
        try:
            data = json.loads(text)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"text: expected a JSON object of RobotSpec fields ({exc})") from None
        return cls.from_dict(data)


# ---------------------------------------------------------------------------- built-ins
# YuMi q_home (rad, chain order j1, j2, j7, j3, j4, j5, j6) was found once, offline, with
# RobotModel.ik (damped least squares): the tool at p = (0.38, -0.20, 0.25) m in the base
# frame (in front of the torso, 0.25 m above the base plane, right arm at y < 0) with the
# gripper pointing straight down, R = diag(1, -1, -1). Among IK solutions from 800
# seeded random starts (4 targets x 5 tool yaws x 40), the best-conditioned one with every
# joint >= 15 % of its range from a limit was refined by a hill climb in the self-motion
# (perturb, re-solve IK, keep if min(sigma_min(J), limit margin) grows). Result: sigma_min
# of the 6x7 Jacobian 0.175, every joint >= 17.5 % of its range from its limits, elbow
# out to the side (y = -0.38 m, z = 0.41 m). The left home solves the mirrored pose
# (y -> -y, R -> P R P, P = diag(1, -1, 1)) from the mirrored right home
# (-q1, q2, -q7, q3, -q4, q5, -q6). Rounded to 1e-6 rad (tool within 1e-6 m of the
# target); tests/test_robots.py checks limits, height, conditioning and no crossing.
# YuMi joint numbers in chain order (YuMi's joint 7 sits between joints 2 and 3).
_YUMI_CHAIN = ("1", "2", "7", "3", "4", "5", "6")
_PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
# Franka's "ready" posture (shared/reference/panda.md).
_PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
# The standard Franka Hand: fingertip centre point 0.1034 m along the flange z axis,
# rotated by -pi/4 about z relative to the flange.
_HAND_QUAT = (math.cos(-math.pi / 8), 0.0, 0.0, math.sin(-math.pi / 8))

BUILTIN_SPECS: dict[str, RobotSpec] = {
    "yumi_right": RobotSpec(
        name="yumi_right",
        file="package:yumi_right.xml",
        joints=tuple(f"yumi_joint_{j}_r" for j in _YUMI_CHAIN),
        tool_frame="yumi_tool_r",
        home=(0.976775, -1.321392, -1.148298, 0.772986, -2.111951, 1.281373, -2.264037),
    ),
    "yumi_left": RobotSpec(
        name="yumi_left",
        file="package:yumi_left.xml",
        joints=tuple(f"yumi_joint_{j}_l" for j in _YUMI_CHAIN),
        tool_frame="yumi_tool_l",
        home=(-0.980413, -1.320855, 1.148393, 0.772911, 2.111701, 1.28071, 2.263741),
    ),
    "panda": RobotSpec(
        name="panda",
        file="package:panda.xml",
        joints=_PANDA_JOINTS,
        tool_frame="panda_flange",
        home=_PANDA_READY,
    ),
    "panda_hand": RobotSpec(
        name="panda_hand",
        file="package:panda.xml",
        joints=_PANDA_JOINTS,
        tool_frame="panda_flange",
        tool_pos=(0.0, 0.0, 0.1034),
        tool_quat=_HAND_QUAT,
        home=_PANDA_READY,
    ),
}


def robot_names() -> tuple[str, ...]:
    """Names of the built-in robots accepted by :func:`load_robot`."""
    return tuple(sorted(BUILTIN_SPECS))


def builtin_spec(name) -> RobotSpec:
    """The built-in :class:`RobotSpec` called ``name``; InvalidInputError listing the known
    names otherwise."""
    if not isinstance(name, str) or name not in BUILTIN_SPECS:
        raise InvalidInputError(
            f"name: expected one of the known robots {', '.join(repr(n) for n in robot_names())} "
            f"(or a RobotSpec, or the path of a .urdf / .xml file), got {name!r}"
        )
    return BUILTIN_SPECS[name]
