"""The peg-in-hole scene: :class:`PegConfig` (every number of the task), the MuJoCo model of
an arm holding the peg over the hole and the matching Pinocchio model
(:func:`build_peg_scene`), the default hole position (:func:`hole_under_tool`) and the
paper's physical hole as a second evaluation scene (:data:`PHYSICAL_HOLE`). The task on it
(control, rates, reward, success, starts) is described in :mod:`es_impedance.envs.peg`.

The scene is built with ``mujoco.MjSpec`` from our own YuMi MJCF
(:mod:`es_impedance.robots`):

* the peg: a solid cylinder, radius 0.023 m (the authors' code; the paper's text says
  diameter 23 mm: ``PegConfig(peg_radius=0.0115, hole_half_width=0.0125)`` gives the
  paper's 23 mm peg in a 25 mm hole), length 0.08 m, density 2000 kg/m^3 (0.266 kg),
  fixed to the gripper body along the flange z axis, its top face ``grasp_offset`` =
  0.09 m from the flange (the gripper's length), so the tip is 0.17 m from the flange. A
  site ``peg_tip`` marks the centre of the tip face.
* the hole: four box walls around a 50 x 50 mm square opening, 40 mm deep, wall
  thickness 20 mm, on a table plate whose top is the hole's floor; opening centre at
  ``hole_position`` = (0.38, -0.20, 0.0) m (top face, world = YuMi body frame), right
  under the tool at the arm's home pose.
* another arm: ``PegInHole(robot="panda")`` (any built-in robot name) hangs the same peg
  from that arm's tool frame and, by default, places the hole under the tool at the
  robot's home (:func:`hole_under_tool`: 0.25 m below it, rounded to 1 mm; the YuMi
  numbers above are that rule's result).
* contacts peg/hole frictionless (condim 1) with a pair margin of 0.002 m, as in the
  block task (on the peg only: MuJoCo >= 3.5 sums the margins of a pair, <= 3.4 takes
  the larger); ``contact_friction=mu`` switches to condim 3 with friction mu.
* ``hole_shape="round"``: a cylindrical hole of radius ``hole_half_width`` built from
  ``hole_segments`` box walls whose inner faces are tangent to that circle (a regular
  polygon, 24 sides by default). :data:`PHYSICAL_HOLE` is the paper's physical variant
  as an evaluation scene: round, 1 mm radial clearance around our peg, friction 0.3, no
  contact margin (a 2 mm margin would be larger than the clearance).
* physics: timestep 0.01 s, RK4, gravity ON (-9.81 m/s^2); the arm's joint damping
  (1.06, 1.09, 0.61, 0.08, 0.08, 0.08, 0.1 N m s/rad) and armature are the model's.
  :data:`PHYSICS` names this physics "reference" and a cheaper one for training, "fast"
  (the integrator and the timestep, frame_skip keeping the 0.05 s policy period; chosen by
  measurement, experiments/peg_physics.py): :func:`physics_scene` gives a scene's settings in
  either; ``train(..., physics="fast")`` trains in it and validates and reports in the
  reference.

Pinocchio sees the same arm plus the peg: the peg's mass and inertia are added to the
last link and a frame ``peg_tip`` is added at the tip, so gravity compensation g(q)
includes the payload and the controller's frame can be the tip (checked against MuJoCo
at construction: tip pose, g(q) and M(q) agree to 1e-9).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np
import pinocchio as pin

from .._validation import is_numeric, require_positive_number
from ..control.spec import DEFAULTS as CONTROLLER_DEFAULTS
from ..exceptions import ESImpedanceError, InvalidInputError
from ..robots import load_robot
from .rewards import ShapedReward
from .task_peg import HORIZON

MAX_JOINT_NOISE = 4.0 * math.pi  # rad: the widest initial_joint_noise (starts are clipped to the limits)

__all__ = ["HOLES", "HOLE_BELOW_TOOL", "PHYSICAL_HOLE", "PHYSICS", "PHYSICS_FIELDS", "PegConfig", "build_peg_scene",
           "hole_scene", "hole_under_tool", "physics_scene"]

_DOWN = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


#: Config overrides of the paper's physical hole as a second evaluation scene (module docstring).
PHYSICAL_HOLE = {"hole_shape": "round", "hole_half_width": 0.024, "contact_friction": 0.3, "margin": 0.0}
HOLES = ("sim", "physical")


def hole_scene(task_kwargs: dict, hole: str) -> dict:
    """``task_kwargs`` of the peg task with its hole replaced: "sim" = our square hole (the
    config defaults), "physical" = :data:`PHYSICAL_HOLE`; every other setting kept."""
    if hole not in HOLES:
        raise InvalidInputError(f"hole: expected one of {HOLES}, got {hole!r}")
    kwargs = {k: v for k, v in dict(task_kwargs).items() if k not in PHYSICAL_HOLE}
    if hole == "physical":
        kwargs.update(PHYSICAL_HOLE)
    return kwargs


#: The config fields a physics variant sets (the rest of the scene is the same in every variant).
PHYSICS_FIELDS = ("integrator", "timestep", "frame_skip")
#: Named physics of the peg scene. "reference": the config defaults (RK4 at 10 ms, 5 physics
#: steps per policy step), the physics every deliverable is validated and reported in. "fast":
#: for training only, the same policy period (timestep x frame_skip = 0.05 s), chosen by
#: measurement against the reference (experiments/peg_physics.py, RESULTS.md "Peg physics"):
#: implicitfast at 10 ms (one collision pass per step instead of RK4's four) was 3.2x faster
#: per episode, penetrated no deeper than RK4, jammed in none of 300 episodes and inserted in
#: the same episodes in our hole; 5 ms was no closer in the physical hole and 1.7x only.
PHYSICS = {
    "reference": {"integrator": "RK4", "timestep": 0.01, "frame_skip": 5},
    "fast": {"integrator": "implicitfast", "timestep": 0.01, "frame_skip": 5},
}


def physics_scene(task_kwargs: dict, physics: str) -> dict:
    """``task_kwargs`` of the peg task with the physics :data:`PHYSICS` [``physics``]: its
    integrator, timestep and frame_skip; every other setting kept. A ``task_kwargs`` that sets
    one of those fields itself is refused (it would be overridden silently)."""
    if not isinstance(physics, str) or physics not in PHYSICS:
        raise InvalidInputError(f"physics: expected one of {tuple(PHYSICS)}, got {physics!r}")
    own = sorted(set(dict(task_kwargs)) & set(PHYSICS_FIELDS))
    if own:
        raise InvalidInputError(f"physics: the task settings set {own} themselves; a named physics "
                                f"({physics!r}) sets {list(PHYSICS_FIELDS)}: give either, not both")
    return {**dict(task_kwargs), **PHYSICS[physics]}


@dataclass(frozen=True)
class PegConfig:
    """Every number of the peg task (SI units); defaults as in the module docstring.

    robot: a built-in robot name (``es_impedance.robots.robot_names()``: "yumi_right",
    "yumi_left", "panda", "panda_hand"). peg_radius, peg_length (m), peg_density (kg/m^3),
    grasp_offset: tool frame to the peg's top face (m). hole_position: centre of the
    opening's top face (m); None: under the tool at the robot's home (:func:`hole_under_tool`).
    hole_half_width (m; the radius of a round hole), hole_shape: "square" | "round",
    hole_segments: walls of a round hole, hole_depth (m), wall_thickness (m).
    start_offset: tip start relative to hole_position (m). goal_depth: tip goal below the
    opening (m). tool_rotation: goal orientation of the control frame (also the start's).
    timestep (s), integrator, frame_skip, horizon (policy steps), gravity (bool).
    rot_stiffness (N m/rad), rot_damping (None: the controller default), joint_damping
    (N m s/rad, the controller's D_q): defaults from ``es_impedance.control.spec.DEFAULTS``. control_frame: "tip" | "flange". inner_loop:
    "physics" | "hold". initial_joint_noise: sigma (rad). contact_friction: None
    (frictionless) or mu. margin (m). reward: :class:`ShapedReward`. success_depth (m),
    success_distance (m), success_criterion: "depth" | "distance".
    """

    robot: str = "yumi_right"
    peg_radius: float = 0.023
    peg_length: float = 0.08
    peg_density: float = 2000.0
    grasp_offset: float = 0.09
    hole_position: tuple[float, float, float] | None = None
    hole_half_width: float = 0.025
    hole_shape: str = "square"
    hole_segments: int = 24
    hole_depth: float = 0.04
    wall_thickness: float = 0.02
    start_offset: tuple[float, float, float] = (0.1, 0.0, 0.1)
    goal_depth: float = 0.04
    tool_rotation: tuple = _DOWN
    timestep: float = 0.01
    integrator: str = "RK4"
    frame_skip: int = 5
    horizon: int = HORIZON
    gravity: bool = True
    rot_stiffness: float = CONTROLLER_DEFAULTS.rot_stiffness
    rot_damping: float | None = None
    joint_damping: float = CONTROLLER_DEFAULTS.joint_damping
    control_frame: str = "tip"
    inner_loop: str = "physics"
    initial_joint_noise: float = 0.0
    contact_friction: float | None = None
    margin: float = 0.002
    reward: ShapedReward = field(default_factory=lambda: ShapedReward(final_position=1.0, rotation=1.0))
    success_depth: float = 0.035
    success_distance: float = 0.004
    success_criterion: str = "depth"

    def __post_init__(self) -> None:
        for name in ("peg_radius", "peg_length", "peg_density", "grasp_offset", "hole_half_width", "hole_depth",
                     "wall_thickness", "timestep", "rot_stiffness", "joint_damping", "success_depth",
                     "success_distance"):
            require_positive_number(getattr(self, name), name)
        for name in ("goal_depth", "initial_joint_noise", "margin"):
            require_positive_number(getattr(self, name), name, allow_zero=True)
        if self.initial_joint_noise > MAX_JOINT_NOISE:
            raise InvalidInputError(f"initial_joint_noise: expected a sigma of at most 4 pi rad per joint (two "
                                    f"turns: starts are clipped to the joint limits, a wider distribution only "
                                    f"piles them up there), got {self.initial_joint_noise!r}")
        if self.rot_damping is not None:
            require_positive_number(self.rot_damping, "rot_damping")
        if self.contact_friction is not None:
            require_positive_number(self.contact_friction, "contact_friction")
        for name in ("frame_skip", "horizon", "hole_segments"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer, got {v!r}")
        if self.hole_position is None:
            object.__setattr__(self, "hole_position", hole_under_tool(self.robot))
        for name in ("hole_position", "start_offset"):
            object.__setattr__(self, name, _triple(getattr(self, name), name))
        R = np.asarray(self.tool_rotation, dtype=np.float64) if is_numeric(self.tool_rotation) else None
        if R is None or R.shape != (3, 3) or np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
            raise InvalidInputError(f"tool_rotation: expected a rotation matrix (3, 3), got {self.tool_rotation!r}")
        object.__setattr__(self, "tool_rotation", tuple(tuple(float(v) for v in row) for row in R))
        if self.peg_radius >= self.hole_half_width:
            raise InvalidInputError(
                f"peg_radius: expected less than hole_half_width = {self.hole_half_width} m (the peg must fit), got {self.peg_radius}"
            )
        if self.goal_depth > self.hole_depth:
            raise InvalidInputError(f"goal_depth: expected at most hole_depth = {self.hole_depth} m, got {self.goal_depth}")
        choices = {"integrator": ("RK4", "Euler", "implicit", "implicitfast"), "control_frame": ("tip", "flange"),
                   "inner_loop": ("physics", "hold"), "success_criterion": ("depth", "distance"),
                   "hole_shape": ("square", "round")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InvalidInputError(f"{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        if not isinstance(self.gravity, bool):
            raise InvalidInputError(f"gravity: expected a bool, got {self.gravity!r}")
        if not isinstance(self.reward, ShapedReward):
            raise InvalidInputError(f"reward: expected a ShapedReward, got {type(self.reward).__name__}")

    @property
    def peg_mass(self) -> float:
        return self.peg_density * math.pi * self.peg_radius**2 * self.peg_length

    @property
    def tip_offset(self) -> float:
        """Flange to the peg tip along the flange z axis (m)."""
        return self.grasp_offset + self.peg_length

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("hole_position", "start_offset"):
            d[k] = list(d[k])
        d["tool_rotation"] = [list(r) for r in self.tool_rotation]
        return d


HOLE_BELOW_TOOL = 0.25  # m, tool frame at home to the opening (YuMi: z 0.25 -> 0.0)


@functools.lru_cache(maxsize=None)
def hole_under_tool(robot: str) -> tuple[float, float, float]:
    """The default hole position for ``robot``: right under its tool frame at q_home,
    HOLE_BELOW_TOOL = 0.25 m below it, rounded to 1 mm (YuMi right: (0.38, -0.20, 0.0);
    Panda: (0.307, 0.0, 0.34))."""
    if not isinstance(robot, str):
        raise InvalidInputError(f"robot: expected a robot name, got {robot!r}")
    arm = load_robot(robot)
    p, _ = arm.forward_kinematics(arm.q_home)
    return tuple(float(v) + 0.0 for v in np.round(p - np.array([0.0, 0.0, HOLE_BELOW_TOOL]), 3))


def build_peg_scene(config: PegConfig):
    """(MjModel, RobotModel) of the arm holding the peg over the hole.

    The RobotModel's Pinocchio model carries the peg's inertia and a ``peg_tip`` frame;
    its tool frame is the control frame of ``config`` ("peg_tip" or the flange).
    """
    arm = load_robot(config.robot)
    spec = arm.mj_spec()
    spec.option.timestep = config.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{config.integrator.upper()}")
    spec.option.gravity = [0.0, 0.0, -9.81 if config.gravity else 0.0]

    r, L = config.peg_radius, config.peg_length
    m = config.peg_mass
    ixx = m * (3 * r * r + L * L) / 12.0
    izz = 0.5 * m * r * r
    com = config.grasp_offset + 0.5 * L
    # The peg hangs from the body that carries the tool site, along the tool's z axis.
    mm = arm.mj_model
    gripper = spec.body(mm.body(int(mm.site_bodyid[arm.tool_site_id])).name)
    site_pos = mm.site_pos[arm.tool_site_id].copy()
    site_R = np.zeros(9)
    mujoco.mju_quat2Mat(site_R, mm.site_quat[arm.tool_site_id])
    site_R = site_R.reshape(3, 3)
    along = lambda z: (site_pos + site_R @ np.array([0.0, 0.0, z])).tolist()  # noqa: E731
    # ipos must be given: left unset, the compiler would put the centre of mass at the body origin + pos again.
    peg = gripper.add_body(name="peg", pos=along(com), quat=mm.site_quat[arm.tool_site_id].tolist(),
                           ipos=[0.0, 0.0, 0.0], mass=m, inertia=[ixx, ixx, izz], explicitinertial=True)
    contact = dict(condim=1, friction=[0.0, 0.0, 0.0]) if config.contact_friction is None else dict(
        condim=3, friction=[config.contact_friction, 0.005, 0.0001])
    peg.add_geom(name="peg", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, 0.5 * L, 0.0], contype=1,
                 conaffinity=0, margin=config.margin, rgba=[0.8, 0.5, 0.2, 1.0], **contact)
    gripper.add_site(name="peg_tip", pos=along(config.tip_offset), quat=mm.site_quat[arm.tool_site_id].tolist(),
                     size=[0.004, 0.004, 0.004])

    hx, hy, hz = config.hole_position
    a, t, depth = config.hole_half_width, config.wall_thickness, config.hole_depth
    # name -> ((dx, dy) centre offset, (sx, sy) half-sizes, yaw angle)
    if config.hole_shape == "square":
        walls = {
            "hole_wall_px": ((a + t / 2, 0.0), (t / 2, a + t), 0.0),
            "hole_wall_nx": ((-a - t / 2, 0.0), (t / 2, a + t), 0.0),
            "hole_wall_py": ((0.0, a + t / 2), (a, t / 2), 0.0),
            "hole_wall_ny": ((0.0, -a - t / 2), (a, t / 2), 0.0),
        }
    else:
        n = config.hole_segments
        half_chord = (a + t) * math.tan(math.pi / n)  # covers the ring out to radius a + t
        walls = {f"hole_wall_{k}": (((a + t / 2) * math.cos(2 * math.pi * k / n), (a + t / 2) * math.sin(2 * math.pi * k / n)),
                                     (t / 2, half_chord), 2 * math.pi * k / n) for k in range(n)}
    world = spec.worldbody
    for name, ((dx, dy), (sx, sy), yaw) in walls.items():
        world.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=[hx + dx, hy + dy, hz - depth / 2],
                       quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
                       size=[sx, sy, depth / 2], contype=1, conaffinity=1, margin=0.0,
                       rgba=[0.5, 0.5, 0.55, 1.0], **contact)
    world.add_geom(name="hole_floor", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[hx, hy, hz - depth - 0.01],
                   size=[0.15, 0.15, 0.01], contype=1, conaffinity=1, margin=0.0,
                   rgba=[0.7, 0.7, 0.7, 1.0], **contact)
    model = spec.compile()

    pm = arm.pin_model.copy()
    tool = pm.frames[arm.tool_frame_id]
    joint = tool.parentJoint
    peg_inertia = pin.Inertia(m, np.array([0.0, 0.0, com]), np.diag([ixx, ixx, izz]))
    pm.inertias[joint] = pm.inertias[joint] + tool.placement.act(peg_inertia)
    tip_placement = tool.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, config.tip_offset]))
    tip_id = pm.addFrame(pin.Frame("peg_tip", joint, tip_placement, pin.FrameType.OP_FRAME))
    if config.control_frame == "tip":
        frame, frame_id, site_id = "peg_tip", int(tip_id), int(model.site("peg_tip").id)
    else:
        frame, frame_id, site_id = arm.tool_frame, arm.tool_frame_id, int(model.site(arm.tool_frame).id)
    robot = dataclasses.replace(arm, pin_model=pm, pin_data=pm.createData(), mj_model=model, tool_frame=frame,
                                tool_frame_id=frame_id, tool_site_id=site_id)
    _check_models(model, robot, int(tip_id))
    return model, robot


def _check_models(model, robot, tip_id: int) -> None:
    data = mujoco.MjData(model)
    pd = robot.pin_model.createData()
    full = np.zeros((model.nv, model.nv))
    q_mid = 0.5 * (robot.lower + robot.upper) + 0.2 * (robot.upper - robot.lower) * np.cos(np.arange(robot.nq))
    for q in (robot.q_home, q_mid):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        pin.framesForwardKinematics(robot.pin_model, pd, q)
        tip = pd.oMf[tip_id].translation
        err = max(
            np.abs(tip - data.site("peg_tip").xpos).max(),
            np.abs(pin.computeGeneralizedGravity(robot.pin_model, pd, q) - data.qfrc_bias).max(),
            np.abs(robot.mass_matrix(q) - full).max(),
        )
        if not err <= 1e-9:
            raise ESImpedanceError(f"peg scene: Pinocchio and MuJoCo disagree by {err:.3g} at q = {q.tolist()}")


def _triple(value, name) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64) if is_numeric(value) else None
    if arr is None or arr.shape != (3,) or not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected a finite 3-vector (m), got {value!r}")
    return float(arr[0]), float(arr[1]), float(arr[2])
