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

from .._validation import is_real_number, real_array
from ..exceptions import InvalidInputError

__all__ = ["ControllerSpec", "ControllerDefaults", "DEFAULTS", "SPEC_VERSION", "OPTION_KEYS"]

SPEC_VERSION = 1
_MAX_DEPTH = 64


@dataclass(frozen=True)
class ControllerDefaults:
    """The controller's default settings, written once: the ControllerSpec fields, the
    CartesianESController and ControllerModel.build arguments, the optional terms
    (:class:`~es_impedance.control.terms.PostureTerm`,
    :class:`~es_impedance.control.terms.JointLimitTerm`), the energy tank and the peg
    task's controller settings all read :data:`DEFAULTS`.

    rot_stiffness: k_rot (N m/rad; the authors held rotation with K_rot = 4 I).
    joint_damping: the nominal D_q (N m s/rad), per joint; a controller built without
    joint_damping (and without rot_damping) derives its gains from the arm's inertia and
    its rate, the nominal values reduced only where the explicit discrete-time loop
    needs it (:mod:`es_impedance.control.sampled_data`: each default gain takes at most
    1/4 of the bound dt lambda_max(M^-1 C) + dt^2/2 lambda_max(M^-1 K) <= 1, which is
    < 2, the stability limit of the sampled loop). rate: the control rate (Hz) the
    controller is checked for. gravity_compensation: add g(q).
    max_goal_speed, max_goal_angular_speed: the goal speed limits (m/s, rad/s) of every
    controller built without them, with or without a tank: ``set_goal`` sets a target that
    ``update(q, qdot, dt)`` approaches at most this fast (0.25 m/s and 1 rad/s, the order of
    the target filters of common Cartesian impedance controllers); ``inf`` for both makes
    ``set_goal`` jump (the former default). max_stiffness_rate: how fast (1/s) ``update``
    moves the stiffness scale to the one ``set_stiffness_scale`` asked for (1: from 1 to 2
    in a second; inf: at once).
    tank_fill_fraction: the fraction of the dissipated power credited to a tank.
    posture_stiffness (N m/rad), joint_limit_margin (rad), joint_limit_stiffness (N m/rad):
    the optional terms' settings.
    """

    rot_stiffness: float = 4.0
    joint_damping: float = 0.1
    rate: float = 1000.0
    gravity_compensation: bool = True
    max_goal_speed: float = 0.25
    max_goal_angular_speed: float = 1.0
    max_stiffness_rate: float = 1.0
    tank_fill_fraction: float = 0.5
    posture_stiffness: float = 1.0
    joint_limit_margin: float = 0.1
    joint_limit_stiffness: float = 10.0


#: the one set of controller defaults (see :class:`ControllerDefaults`)
DEFAULTS = ControllerDefaults()

#: CartesianESController(..., **NO_RATE_LIMITS): set_goal and set_stiffness_scale apply at
#: once (no tank), as before the rate limits were on by default (outside the guarantee)
NO_RATE_LIMITS = {"max_goal_speed": math.inf, "max_goal_angular_speed": math.inf, "max_stiffness_rate": math.inf}


def _nesting_depth(text: str) -> int:
    """The deepest bracket nesting of JSON ``text`` outside strings (linear scan; json.loads
    would exhaust the recursion limit on 100 000 brackets)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > _MAX_DEPTH:
                    return deepest
        elif ch in "]}":
            depth -= 1
    return deepest


def _tuple(value, name: str, shape: tuple[int, ...] | None = None):
    """Finite real numbers (a scalar, a vector or a matrix) as a float / tuple; a bool, a
    string ("1.5") or a complex number is refused, never converted."""
    if value is None:
        return None
    try:
        a = real_array(value, name)
    except InvalidInputError:
        raise InvalidInputError(f"{name}: expected real numbers (not booleans or strings), got {value!r}") from None
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected numbers, got {value!r}") from None
    if a.dtype != np.float64 or a.ndim > 2:
        raise InvalidInputError(f"{name}: expected numbers (a scalar, a vector or a matrix), got {value!r}")
    if shape is not None and a.shape != shape:
        raise InvalidInputError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInputError(f"{name}: expected finite values, got {value!r}")
    return a.item() if a.ndim == 0 else tuple(map(tuple, a)) if a.ndim == 2 else tuple(float(v) for v in a)


def _positive(value, name: str, unit: str) -> float:
    if not is_real_number(value) or not math.isfinite(float(value)) or float(value) <= 0:
        raise InvalidInputError(f"{name}: expected a finite number > 0 ({unit}), got {value!r}")
    return float(value)


def _bool(value, name: str) -> bool:
    """True or False only (a JSON "false" string is not False, and 0 / 1 are not booleans)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(f"{name}: expected true or false (a boolean), got {type(value).__name__} {value!r}")
    return bool(value)


#: the CartesianESController arguments ``options`` may carry (what the spec has no field for)
OPTION_KEYS = ("tank", "max_goal_speed", "max_goal_angular_speed", "max_stiffness_rate", "rate_limits", "feedforward")
_RATE_UNITS = {"max_goal_speed": "m/s", "max_goal_angular_speed": "rad/s", "max_stiffness_rate": "1/s"}
#: the arguments ``build`` sets from the spec's own fields: ``options`` cannot override them
_BUILT_FROM_FIELDS = ("rot_stiffness", "rot_damping", "joint_damping", "posture", "joint_limits", "torque_limits",
                      "goal", "gravity_compensation", "rate")
_TANK_KEYS = ("capacity", "initial", "fill_fraction")


def _check_options(options: dict) -> dict:
    """``options`` validated key by key (see :data:`OPTION_KEYS`): known keys only, none
    that the spec's own fields set, real numbers for numbers and booleans for booleans."""
    own = {f.name for f in fields(ControllerSpec)} | set(_BUILT_FROM_FIELDS)
    for key in options:
        if key in own:
            raise InvalidInputError(f"options.{key}: the spec sets {key} from its own field; options cannot "
                                    f"override it (options take only {', '.join(OPTION_KEYS)})")
        if key not in OPTION_KEYS:
            raise InvalidInputError(f"options: unknown key {key!r} (known: {', '.join(OPTION_KEYS)})")
    out = {}
    for key, value in options.items():
        if key == "tank":
            if value is not None:
                if not isinstance(value, dict) or "capacity" not in value or set(value) - set(_TANK_KEYS):
                    raise InvalidInputError(f"options.tank: expected null or an object with 'capacity' (and "
                                            f"optionally 'initial', 'fill_fraction'), got {value!r}")
                for k, v in value.items():
                    if not is_real_number(v) or not math.isfinite(float(v)):
                        raise InvalidInputError(f"options.tank.{k}: expected a finite number (J or a fraction), "
                                                f"got {type(v).__name__} {v!r}")
            out[key] = value
        elif key in ("feedforward", "rate_limits"):
            out[key] = _bool(value, f"options.{key}")
        else:
            out[key] = None if value is None else _positive(value, f"options.{key}", _RATE_UNITS[key])
    if out.get("rate_limits") is False and any(out.get(k) is not None for k in _RATE_UNITS):
        raise InvalidInputError(f"options.rate_limits: false turns every rate limit off; it cannot go with "
                                f"{', '.join(k for k in _RATE_UNITS if out.get(k) is not None)}")
    return out


def _no_duplicates(pairs):
    """json object_pairs_hook: a key given twice is refused (the second would win silently)."""
    keys = [k for k, _ in pairs]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise InvalidInputError(f"spec: duplicated keys {dup}")
    return dict(pairs)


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
            (see CartesianESController; rot_damping, joint_damping None: the defaults from
            the arm's inertia and the rate).
        posture: None or {"stiffness", "q_ref" (None: home), "projected"}.
        joint_limits: None or {"margin" (rad), "stiffness" (N m/rad)}.
        torque_limits: None, "robot" or ((lower,) * nq, (upper,) * nq) (N m).
        options: further CartesianESController keyword arguments (JSON types only):
            tank, max_goal_speed, max_goal_angular_speed, max_stiffness_rate, feedforward,
            and ``"rate_limits": false`` for NO_RATE_LIMITS (JSON has no inf).
    """

    robot: Any = "yumi_right"
    tool_frame: str | None = None
    goal_position: tuple | None = None
    goal_rotation: tuple | None = None
    rate: float = DEFAULTS.rate
    rot_stiffness: float = DEFAULTS.rot_stiffness
    rot_damping: Any = None
    joint_damping: Any = None
    gravity_compensation: bool = DEFAULTS.gravity_compensation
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
        object.__setattr__(self, "gravity_compensation", _bool(self.gravity_compensation, "gravity_compensation"))
        if self.posture is not None:
            if not isinstance(self.posture, dict):
                raise InvalidInputError(f"posture: expected null or an object, got {self.posture!r}")
            p = dict(self.posture)
            unknown = set(p) - {"stiffness", "q_ref", "projected"}
            if unknown:
                raise InvalidInputError(f"posture: unknown keys {sorted(unknown)} (known: stiffness, q_ref, projected)")
            object.__setattr__(self, "posture", {"stiffness": _tuple(p.get("stiffness", DEFAULTS.posture_stiffness),
                                                                           "posture.stiffness"),
                                                 "q_ref": _tuple(p.get("q_ref"), "posture.q_ref"),
                                                 "projected": _bool(p.get("projected", False), "posture.projected")})
        if self.joint_limits is not None:
            if not isinstance(self.joint_limits, dict):
                raise InvalidInputError(f"joint_limits: expected null or an object, got {self.joint_limits!r}")
            j = dict(self.joint_limits)
            unknown = set(j) - {"margin", "stiffness"}
            if unknown:
                raise InvalidInputError(f"joint_limits: unknown keys {sorted(unknown)} (known: margin, stiffness)")
            object.__setattr__(self, "joint_limits", {"margin": _positive(j.get("margin", DEFAULTS.joint_limit_margin),
                                                                          "joint_limits.margin", "rad"),
                                                      "stiffness": _positive(j.get("stiffness", DEFAULTS.joint_limit_stiffness),
                                                                             "joint_limits.stiffness", "N m/rad")})
        tl = self.torque_limits
        if isinstance(tl, str) and tl != "robot":
            raise InvalidInputError(f"torque_limits: expected None, 'robot' or (lower, upper), got {tl!r}")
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
        object.__setattr__(self, "options", _check_options(opts))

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
        """The spec of a :meth:`to_dict` dict, read with a strict schema: every key known
        (``version`` required and equal to :data:`SPEC_VERSION`), numbers real numbers
        (no strings), booleans booleans, ``options`` only what the fields do not set."""
        if not isinstance(data, dict):
            raise InvalidInputError(f"spec: expected a dict from ControllerSpec.to_dict(), got {type(data).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names - {"version"}
        if unknown:
            raise InvalidInputError(f"spec: unknown keys {sorted(unknown)}")
        version = data.get("version", "<absent>")
        if isinstance(version, bool) or version != SPEC_VERSION:
            raise InvalidInputError(f"spec.version: expected {SPEC_VERSION} (this library reads spec version "
                                    f"{SPEC_VERSION}; ControllerSpec.to_dict() writes it), got {version!r}")
        return cls(**{k: v for k, v in data.items() if k in names})

    @classmethod
    def from_json(cls, text) -> "ControllerSpec":
        """:meth:`from_dict` of JSON text (str, or bytes in UTF-8). Text that is not UTF-8,
        not JSON, nested deeper than 64 levels, or that repeats a key is refused with an
        InvalidInputError (one line), never another exception."""
        if isinstance(text, (bytes, bytearray, memoryview)):
            try:
                text = bytes(text).decode("utf-8")
            except UnicodeDecodeError as exc:
                raise InvalidInputError(f"spec: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        if not isinstance(text, str):
            raise InvalidInputError(f"spec: expected JSON text (str or UTF-8 bytes), got {type(text).__name__}")
        depth = _nesting_depth(text)
        if depth > _MAX_DEPTH:
            raise InvalidInputError(f"spec: JSON nested {depth} levels deep (a spec has at most {_MAX_DEPTH})")
        try:
            data = json.loads(text, object_pairs_hook=_no_duplicates)
        except InvalidInputError:
            raise
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"spec: not JSON ({exc})") from None
        except (RecursionError, ValueError) as exc:
            raise InvalidInputError(f"spec: unreadable JSON ({type(exc).__name__})") from None
        return cls.from_dict(data)

    # ------------------------------------------------------------------ building
    def robot_model(self):
        """A fresh RobotModel (``es.load_robot``)."""
        from ..robots import load_robot

        r = self.robot
        if isinstance(r, dict):
            from .. import robots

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

    def arguments(self, robot=None) -> tuple:
        """(robot, keyword arguments) of the CartesianESController this spec describes:
        ``robot`` (or a fresh :meth:`robot_model`) and the law's settings, the goal
        (position, rotation) and the options. ``robot``: an already loaded RobotModel of
        this spec's robot (saves a load)."""
        from .terms import JointLimitTerm, PostureTerm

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
        kwargs = dict(rot_stiffness=self.rot_stiffness, posture=posture, joint_limits=limits, torque_limits=tl,
                      goal=(p, R), gravity_compensation=bool(self.gravity_compensation), rate=self.rate)
        if self.rot_damping is not None:
            kwargs["rot_damping"] = np.asarray(self.rot_damping)
        if self.joint_damping is not None:
            kwargs["joint_damping"] = np.asarray(self.joint_damping)
        options = dict(self.options)
        if options.pop("rate_limits", True) is False:
            options.update(NO_RATE_LIMITS)  # JSON has no inf: "rate_limits": false stands for it
        kwargs.update(options)
        return rob, kwargs

    def build(self, policy, robot=None):
        """The CartesianESController this spec describes, with ``policy`` (dim 3).
        ``robot``: an already loaded RobotModel of this spec's robot (saves a load)."""
        from .controller import CartesianESController

        rob, kwargs = self.arguments(robot)
        return CartesianESController(rob, policy, **kwargs)

    def build_model(self, policy, robot=None):
        """The immutable :class:`~es_impedance.control.model.ControllerModel` and the
        initial :class:`~es_impedance.control.model.ControllerState` (goal, tank) this spec
        describes, with ``policy`` (dim 3): (model, state)."""
        from .model import ControllerModel
        from .state import ControllerState

        rob, kwargs = self.arguments(robot)
        goal, tank = kwargs.pop("goal"), kwargs.pop("tank", None)
        model = ControllerModel.build(rob, policy, with_tank=tank is not None, **kwargs)
        return model, ControllerState.initial(model, goal, tank)

    @property
    def robot_name(self) -> str:
        return self.robot if isinstance(self.robot, str) else str(self.robot.get("name", "custom"))
