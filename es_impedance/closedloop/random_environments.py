"""Seeded random passive environments for an arm's tool (:mod:`es_impedance.closedloop.passive`).

:func:`random_environment` draws a seeded random :class:`~es_impedance.closedloop.passive.ToolEnvironment`
near a point; :func:`tool_environments` is the matching hypothesis strategy;
:func:`tool_geometry_center` gives the point to aim obstacles at so the tool touches them.
"""

from __future__ import annotations

import math
from typing import Sequence

import mujoco
import numpy as np

from ..exceptions import InvalidInputError
from .passive import (
    PAYLOAD_RATING,
    Obstacle,
    Payload,
    ToolEnvironment,
    ToolSpring,
    Wall,
    check_scalar,
    check_vector3,
    build_scene,
)

__all__ = ["random_environment", "tool_environments", "tool_geometry_center"]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(10.0 ** rng.uniform(math.log10(lo), math.log10(hi)))


def _random_spd(rng: np.random.Generator, lo: float, hi: float) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    eig = [_log_uniform(rng, lo, hi) for _ in range(3)]
    return Q @ np.diag(eig) @ Q.T


def random_environment(
    robot,
    seed=None,
    *,
    center=None,
    q0=None,
    obstacle_center=None,
    kinds: Sequence[str] = ("spring", "wall", "obstacle"),
    max_elements: int = 2,
    payload_probability: float = 0.5,
    max_payload: float = PAYLOAD_RATING,
    spring_stiffness: tuple[float, float] = (10.0, 500.0),
    wall_stiffness: tuple[float, float] = (200.0, 5000.0),
    max_tries: int = 20,
) -> ToolEnvironment:
    """A seeded random passive environment near ``center`` (default: the tool at home).

    Draws 1..max_elements elements of the given ``kinds``:
    * "spring": anchor within ~5 cm of center, SPD stiffness log-uniform in
      ``spring_stiffness`` (N/m), damping 0..20 N s/m (isotropic or SPD);
    * "wall": random normal, plane within +-3 cm of center (so the tool may start inside
      it), stiffness log-uniform in ``wall_stiffness``, damping 0..50 N s/m;
    * "obstacle": a sphere (radius 2..5 cm) or box (half-sizes 1..5 cm) whose surface is
      0..4 cm from ``obstacle_center`` (default: center) in a random direction; pass the
      centre of the tool's geometry at the goal (:func:`tool_geometry_center`) to make the
      tool touch it on arrival.
    With probability ``payload_probability`` a payload of mass U(0.05, max_payload) kg
    at a random offset (<= 6 cm) in the tool frame.

    When q0 is given, a rigid obstacle that touches the robot at q0 is redrawn (MuJoCo's
    contact penetration energy is not observable, so a run must start out of contact).
    seed: int or numpy Generator.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if center is None:
        center = robot.forward_kinematics(robot.q_home)[0]
    center = check_vector3(center, "center")
    ob_center = center if obstacle_center is None else check_vector3(obstacle_center, "obstacle_center")
    kinds = tuple(kinds)
    allowed = ("spring", "wall", "obstacle")
    if not kinds or any(k not in allowed for k in kinds):
        raise InvalidInputError(f"kinds: expected a non-empty subset of {allowed}, got {kinds!r}")
    if isinstance(max_elements, bool) or not isinstance(max_elements, (int, np.integer)) or max_elements < 0:
        raise InvalidInputError(f"max_elements: expected an integer >= 0, got {max_elements!r}")
    max_payload = check_scalar(max_payload, "max_payload", False, "kg")
    if max_payload > PAYLOAD_RATING:
        raise InvalidInputError(f"max_payload: expected <= the {PAYLOAD_RATING} kg rating, got {max_payload!r}")
    q0 = None if q0 is None else robot.check_q(q0, "q0")
    n = int(rng.integers(1, max_elements + 1)) if max_elements > 0 else 0
    elements = []
    for _ in range(n):
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == "spring":
            K = _random_spd(rng, *spring_stiffness) if rng.random() < 0.5 else _log_uniform(rng, *spring_stiffness)
            B = rng.uniform(0.0, 20.0) if rng.random() < 0.5 else _random_spd(rng, 0.1, 20.0)
            elements.append(ToolSpring(center + 0.05 * rng.standard_normal(3) / math.sqrt(3), K, B))
        elif kind == "wall":
            nrm = _unit(rng)
            elements.append(Wall(center + rng.uniform(-0.03, 0.03) * nrm, nrm,
                                 _log_uniform(rng, *wall_stiffness), rng.uniform(0.0, 50.0)))
        else:
            elements.append(_random_obstacle(rng, robot, ob_center, q0, max_tries))
    payload = None
    if rng.random() < payload_probability:
        off = rng.uniform(-1.0, 1.0, 3) * np.array([0.03, 0.03, 0.06])
        payload = Payload(float(rng.uniform(0.05, max_payload)), off, 0.02)
    return ToolEnvironment(tuple(e for e in elements if e is not None), payload)


def _random_obstacle(rng, robot, center, q0, max_tries):
    for _ in range(max_tries):
        if rng.random() < 0.5:
            shape, size = "sphere", (float(rng.uniform(0.02, 0.05)),)
            extent = size[0]
        else:
            shape, size = "box", tuple(float(s) for s in rng.uniform(0.01, 0.05, 3))
            extent = float(np.linalg.norm(size))
        pos = center + _unit(rng) * (extent + rng.uniform(0.0, 0.04))
        q = rng.standard_normal(4)
        ob = Obstacle(shape, pos, size, tuple(q / np.linalg.norm(q)))
        if q0 is None:
            return ob
        scene = build_scene(robot, (ob,))
        data = mujoco.MjData(scene.mj_model)
        data.qpos[:] = q0
        mujoco.mj_forward(scene.mj_model, data)
        if scene.robot_contacts(data) == 0:
            return ob
    return None


def tool_geometry_center(robot, q) -> np.ndarray:
    """Mean world position (m) of the geoms on the tool's body at joint positions q."""
    q = robot.check_q(q, "q")
    m = robot.mj_model
    data = robot.make_mj_data(q)
    body = int(m.site_bodyid[robot.tool_site_id])
    ids = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == body]
    if not ids:
        return data.site_xpos[robot.tool_site_id].copy()
    return data.geom_xpos[ids].mean(axis=0)


def tool_environments(robot, *, center=None, q0=None, **kwargs):
    """Hypothesis strategy of :func:`random_environment` draws (one seed per example)."""
    from hypothesis import strategies as st

    return st.integers(0, 2**32 - 1).map(
        lambda s: random_environment(robot, s, center=center, q0=q0, **kwargs)
    )
