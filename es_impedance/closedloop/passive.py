"""Passive environments for an arm's tool, for closed-loop passivity tests in MuJoCo (the
verifier's test scenes and :mod:`es_impedance.closedloop.simulate`; a module of its own, not a
learning task under ``es_impedance.envs``).

Every element is passive: it stores an energy E >= 0 (zero when untouched) and dissipates
a power P >= 0, so the work it does on the robot over any interval is at most the energy
it held at the start. Positions are world-frame (m), velocities m/s, forces N, energies J.

Force elements act at the tool-site origin p with velocity pdot = J_p qdot; the simulator
applies them as joint torques tau = J_p^T f through ``qfrc_applied``:

* :class:`ToolSpring`  f = -K (p - a) - B pdot, E = 1/2 (p - a)^T K (p - a), P = pdot^T B pdot
  (K SPD, B PSD; a zero-rest-length spring-damper to an anchor a).
* :class:`Wall`        half-space {n . (p - c) >= 0}; penetration s = max(0, n . (c - p));
  while s > 0: f = n max(0, k s - b n . pdot) (a penalty contact that pushes, never pulls),
  E = 1/2 k s^2, P = -(f_n - k s) (n . pdot) >= 0.

Geometry elements are real MuJoCo geoms (static, on the world body) compiled into a copy of
the robot's MJCF with ``mujoco.MjSpec`` (:func:`build_scene`); MuJoCo's soft contact
constraints act on any robot geom that touches them (robot geoms have contype 1, obstacles
conaffinity 1, so obstacles touch the arm but not each other):

* :class:`Obstacle`    sphere, box or capsule. Its stored energy (the constraint's
  penetration) is not observable, so it enters a ledger as the work of the constraint forces.

:class:`Payload`: a point-like extra mass (<= the 0.5 kg rating) rigidly attached to the tool
body, added to the MuJoCo model only. A controller whose gravity compensation uses the
nominal (Pinocchio) model does not know it, so its weight is an external conservative force
with potential U = -m g . c (c the payload's centre of mass), which a ledger must include.

Seeded random environments: :mod:`es_impedance.closedloop.random_environments`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import mujoco
import numpy as np

from ..exceptions import InvalidInputError

__all__ = [
    "PAYLOAD_RATING",
    "ToolSpring",
    "Wall",
    "Obstacle",
    "Payload",
    "ToolEnvironment",
    "Scene",
    "build_scene",
    "as_environment",
    "check_vector3",
    "check_scalar",
]

PAYLOAD_RATING = 0.5  # kg, YuMi datasheet payload per arm


# ---------------------------------------------------------------------- validation
def check_vector3(value, name: str) -> np.ndarray:
    """A finite (3,) float64 copy of ``value`` (m), else InvalidInputError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected 3 real numbers (m), got {value!r}") from None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise InvalidInputError(f"{name}: expected a finite array of shape (3,), got {value!r}")
    return arr.copy()


def _gain(value, name: str, allow_zero: bool, unit: str) -> np.ndarray:
    """Scalar (isotropic) or symmetric (3, 3) gain; SPD, or PSD when allow_zero."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a scalar or a (3, 3) matrix ({unit}), got {value!r}") from None
    if arr.ndim == 0:
        arr = float(arr) * np.eye(3)
    if arr.shape != (3, 3) or not np.isfinite(arr).all() or not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise InvalidInputError(f"{name}: expected a finite scalar or symmetric (3, 3) matrix ({unit}), got {value!r}")
    arr = 0.5 * (arr + arr.T)
    lo = float(np.linalg.eigvalsh(arr).min())
    if lo < 0 or (lo == 0 and not allow_zero):
        kind = "positive semi-definite (>= 0)" if allow_zero else "positive definite (> 0)"
        raise InvalidInputError(f"{name}: expected a {kind} gain ({unit}), got eigenvalues {np.linalg.eigvalsh(arr)}")
    return arr


def check_scalar(value, name: str, allow_zero: bool, unit: str) -> float:
    """A finite number > 0 (>= 0 with ``allow_zero``) in ``unit``, else InvalidInputError."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a number ({unit}), got {value!r}") from None
    if not math.isfinite(out) or out < 0 or (out == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{name}: expected a finite number {bound} ({unit}), got {value!r}")
    return out


# ---------------------------------------------------------------------- force elements
@dataclass(frozen=True)
class ToolSpring:
    """Spring-damper from the tool to a fixed anchor: f = -K (p - anchor) - B pdot.

    anchor: (3,) m, world frame. stiffness K: N/m, scalar > 0 or SPD (3, 3).
    damping B: N s/m, scalar >= 0 or PSD (3, 3).
    """

    anchor: np.ndarray
    stiffness: float | np.ndarray = 100.0
    damping: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "anchor", check_vector3(self.anchor, "anchor"))
        object.__setattr__(self, "stiffness", _gain(self.stiffness, "stiffness", False, "N/m"))
        object.__setattr__(self, "damping", _gain(self.damping, "damping", True, "N s/m"))

    def force(self, p: np.ndarray, pdot: np.ndarray) -> np.ndarray:
        """Force on the tool (N)."""
        return -self.stiffness @ (p - self.anchor) - self.damping @ pdot

    def energy(self, p: np.ndarray) -> float:
        """Stored energy 1/2 e^T K e, e = p - anchor (J)."""
        e = p - self.anchor
        return 0.5 * float(e @ self.stiffness @ e)

    def dissipation(self, p: np.ndarray, pdot: np.ndarray) -> float:
        """Power dissipated by the damper, pdot^T B pdot (W)."""
        return float(pdot @ self.damping @ pdot)


@dataclass(frozen=True)
class Wall:
    """One-sided penalty wall: the free side is {n . (p - point) >= 0}.

    point: (3,) m on the wall plane. normal: (3,) pointing into the free side (normalised).
    stiffness k: N/m > 0. damping b: N s/m >= 0 (acts only during penetration and never
    makes the contact pull).
    """

    point: np.ndarray
    normal: np.ndarray
    stiffness: float = 1000.0
    damping: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", check_vector3(self.point, "point"))
        n = check_vector3(self.normal, "normal")
        norm = float(np.linalg.norm(n))
        if not norm > 1e-12:
            raise InvalidInputError(f"normal: expected a non-zero direction, got {self.normal!r}")
        object.__setattr__(self, "normal", n / norm)
        object.__setattr__(self, "stiffness", check_scalar(self.stiffness, "stiffness", False, "N/m"))
        object.__setattr__(self, "damping", check_scalar(self.damping, "damping", True, "N s/m"))

    def penetration(self, p: np.ndarray) -> float:
        """s = max(0, n . (point - p)) (m)."""
        return max(0.0, float(self.normal @ (self.point - p)))

    def _normal_force(self, s: float, pdot: np.ndarray) -> float:
        return max(0.0, self.stiffness * s - self.damping * float(self.normal @ pdot))

    def force(self, p: np.ndarray, pdot: np.ndarray) -> np.ndarray:
        s = self.penetration(p)
        if s <= 0.0:
            return np.zeros(3)
        return self._normal_force(s, pdot) * self.normal

    def energy(self, p: np.ndarray) -> float:
        s = self.penetration(p)
        return 0.5 * self.stiffness * s * s

    def dissipation(self, p: np.ndarray, pdot: np.ndarray) -> float:
        s = self.penetration(p)
        if s <= 0.0:
            return 0.0
        return -(self._normal_force(s, pdot) - self.stiffness * s) * float(self.normal @ pdot)


# ---------------------------------------------------------------------- geometry elements
_GEOM_TYPES = {
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
}


@dataclass(frozen=True)
class Obstacle:
    """A rigid static obstacle compiled into the MuJoCo scene.

    shape: "sphere" (size = (radius,)), "box" (size = half-extents (3,)) or "capsule"
    (size = (radius, half-length)). position: (3,) m. quat: (w, x, y, z) orientation.
    solref / solimp: MuJoCo soft-contact parameters (None: MuJoCo defaults).
    """

    shape: str
    position: np.ndarray
    size: tuple[float, ...]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    solref: tuple[float, float] | None = None
    solimp: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.shape not in _GEOM_TYPES:
            raise InvalidInputError(f"shape: expected one of {sorted(_GEOM_TYPES)}, got {self.shape!r}")
        object.__setattr__(self, "position", check_vector3(self.position, "position"))
        need = {"sphere": 1, "box": 3, "capsule": 2}[self.shape]
        try:
            size = tuple(float(s) for s in np.atleast_1d(np.asarray(self.size, dtype=np.float64)))
        except (TypeError, ValueError):
            raise InvalidInputError(f"size: expected {need} positive numbers (m), got {self.size!r}") from None
        if len(size) != need or not all(math.isfinite(s) and s > 0 for s in size):
            raise InvalidInputError(f"size: a {self.shape} needs {need} finite sizes > 0 (m), got {self.size!r}")
        object.__setattr__(self, "size", size)
        qa = np.asarray(self.quat, dtype=np.float64)
        if qa.shape != (4,) or not np.isfinite(qa).all() or np.linalg.norm(qa) < 1e-12:
            raise InvalidInputError(f"quat: expected a non-zero quaternion (w, x, y, z), got {self.quat!r}")
        object.__setattr__(self, "quat", tuple(float(v) for v in qa / np.linalg.norm(qa)))


@dataclass(frozen=True)
class Payload:
    """Extra mass rigidly attached to the tool body, in the MuJoCo model only.

    mass: kg, 0 < mass <= 0.5 (the rating). offset: centre of mass in the tool-site frame
    (m). radius: of the solid sphere that gives its inertia 2/5 m r^2 (m).
    """

    mass: float
    offset: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.05]))
    radius: float = 0.02

    def __post_init__(self) -> None:
        m = check_scalar(self.mass, "mass", False, "kg")
        if m > PAYLOAD_RATING:
            raise InvalidInputError(f"mass: expected a payload within the {PAYLOAD_RATING} kg rating, got {self.mass!r} kg")
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "offset", check_vector3(self.offset, "offset"))
        object.__setattr__(self, "radius", check_scalar(self.radius, "radius", False, "m"))


@dataclass(frozen=True)
class ToolEnvironment:
    """A set of passive elements and an optional payload."""

    elements: tuple = ()
    payload: Payload | None = None

    def __post_init__(self) -> None:
        els = tuple(self.elements)
        for i, e in enumerate(els):
            if not isinstance(e, (ToolSpring, Wall, Obstacle)):
                raise InvalidInputError(
                    f"environment[{i}]: expected a ToolSpring, Wall or Obstacle, got {type(e).__name__}"
                )
        object.__setattr__(self, "elements", els)
        if self.payload is not None and not isinstance(self.payload, Payload):
            raise InvalidInputError(f"payload: expected a Payload or None, got {type(self.payload).__name__}")

    @property
    def force_elements(self) -> tuple:
        return tuple(e for e in self.elements if isinstance(e, (ToolSpring, Wall)))

    @property
    def obstacles(self) -> tuple:
        return tuple(e for e in self.elements if isinstance(e, Obstacle))

    def describe(self) -> list[dict]:
        """JSON-friendly description of every element (and the payload)."""
        out = []
        for e in self.elements:
            d = {"type": type(e).__name__}
            for k, v in e.__dict__.items():
                d[k] = np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v
            out.append(d)
        if self.payload is not None:
            out.append({"type": "Payload", "mass": self.payload.mass, "offset": self.payload.offset.tolist(),
                        "radius": self.payload.radius})
        return out


def as_environment(environment=(), payload: Payload | None = None) -> ToolEnvironment:
    """Normalise (ToolEnvironment | element | sequence of elements, payload) to a ToolEnvironment.
    A payload given explicitly replaces the environment's own."""
    if isinstance(environment, ToolEnvironment):
        env = environment
    elif isinstance(environment, (ToolSpring, Wall, Obstacle)):
        env = ToolEnvironment((environment,))
    else:
        if isinstance(environment, (str, bytes)) or not isinstance(environment, Sequence):
            raise InvalidInputError(
                f"environment: expected a ToolEnvironment or a sequence of ToolSpring/Wall/Obstacle, "
                f"got {type(environment).__name__}"
            )
        env = ToolEnvironment(tuple(environment))
    if payload is not None:
        if not isinstance(payload, Payload):
            raise InvalidInputError(f"payload: expected a Payload or None, got {type(payload).__name__}")
        env = ToolEnvironment(env.elements, payload)
    return env


# ---------------------------------------------------------------------- MuJoCo scene
@dataclass(eq=False)
class Scene:
    """A compiled MuJoCo model of the robot plus obstacles and payload.

    mj_model: the compiled model. payload_body_id: MuJoCo body of the payload (-1: none).
    obstacle_geom_ids: MuJoCo geom ids of the obstacles, in environment order.
    """

    mj_model: mujoco.MjModel
    tool_site_id: int
    payload_body_id: int
    payload_mass: float
    obstacle_geom_ids: tuple[int, ...]
    environment: ToolEnvironment

    def payload_energy(self, data: mujoco.MjData) -> float:
        """U = -m g . c of the payload (J), c its centre of mass; 0 without payload."""
        if self.payload_body_id < 0:
            return 0.0
        return -self.payload_mass * float(self.mj_model.opt.gravity @ data.xipos[self.payload_body_id])

    def robot_contacts(self, data: mujoco.MjData) -> int:
        """Number of active contacts involving an obstacle geom."""
        if not self.obstacle_geom_ids or data.ncon == 0:
            return 0
        geoms = data.contact.geom[: data.ncon]
        return int(np.isin(geoms, self.obstacle_geom_ids).any(axis=1).sum())


def build_scene(robot, environment=(), payload: Payload | None = None) -> Scene:
    """Compile a copy of ``robot``'s MJCF with the environment's obstacles and the payload.

    Without obstacles and payload this is the robot's own model (not a copy).
    """
    env = as_environment(environment, payload)
    site = robot.mj_model.site(robot.tool_site_id)
    if not env.obstacles and env.payload is None:
        return Scene(robot.mj_model, robot.tool_site_id, -1, 0.0, (), env)
    spec = robot.mj_spec()
    for i, ob in enumerate(env.obstacles):
        size = list(ob.size) + [0.0] * (3 - len(ob.size))
        kw = dict(name=f"es_obstacle_{i}", type=_GEOM_TYPES[ob.shape], size=size, pos=ob.position.tolist(),
                  quat=list(ob.quat), contype=0, conaffinity=1, rgba=[0.8, 0.3, 0.2, 0.6])
        if ob.solref is not None:
            kw["solref"] = list(ob.solref)
        if ob.solimp is not None:
            kw["solimp"] = list(ob.solimp)
        spec.worldbody.add_geom(**kw)
    if env.payload is not None:
        pl = env.payload
        tool_body = robot.mj_model.body(int(robot.mj_model.site_bodyid[robot.tool_site_id])).name
        parent = spec.body(tool_body)
        # the offset is given in the tool-site frame; place it in the tool body's frame
        R_site = _quat_to_mat(robot.mj_model.site_quat[robot.tool_site_id])
        pos = robot.mj_model.site_pos[robot.tool_site_id] + R_site @ pl.offset
        body = parent.add_body(name="es_payload", pos=pos.tolist())
        body.mass = pl.mass
        body.ipos = [0.0, 0.0, 0.0]  # centre of mass at the body origin
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.inertia = [0.4 * pl.mass * pl.radius**2] * 3
        body.explicitinertial = True
        body.add_geom(name="es_payload_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[pl.radius, 0, 0],
                      contype=0, conaffinity=0, rgba=[0.2, 0.4, 0.9, 0.8])
    model = spec.compile()
    obstacle_ids = tuple(int(model.geom(f"es_obstacle_{i}").id) for i in range(len(env.obstacles)))
    payload_id = int(model.body("es_payload").id) if env.payload is not None else -1
    site_id = int(model.site(site.name).id)
    return Scene(model, site_id, payload_id, 0.0 if env.payload is None else env.payload.mass, obstacle_ids, env)


def _quat_to_mat(quat) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)
