"""Two arms of our own, written as a new user would write them: URDFs built from the
published Denavit-Hartenberg tables and link masses of a UR5e (6-DOF) and a Kinova Gen3
(7-DOF), with no ``<armature>`` (vendors' URDFs carry none). Not the vendors' files: the
link inertias are solid cylinders along each link (our own approximation), so the arms are
"UR5e-like" and "Gen3-like", close enough in their inertias that the controller's
defaults meet what a user's own URDF of these arms would give them.

Standard DH (frame i from frame i-1): T_i = Rz(theta_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
In the URDF, link i is frame i-1 turned by the joint angle about its z axis; the fixed part
Tz(d_i) Tx(a_i) Rx(alpha_i) (and the next joint's offset Rz(offset_{i+1})) is the origin of
joint i+1 in link i, and the last one is the fixed joint to the leaf ``tool0`` (the flange).

    python tests/own_arms.py          # rewrites tests/data/ur5e_like.urdf, gen3_like.urdf

``tests/test_own_arm.py`` checks that the committed files equal :func:`ur5e_like_urdf` and
:func:`gen3_like_urdf`.

Units: m, kg, kg m^2, rad, N m, rad/s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"
PI = math.pi

# UR5e, published DH (Universal Robots, "DH parameters for calculations of kinematics and
# dynamics"): a, d, alpha per joint; link masses; centres of mass in the DH frame of each link.
UR5E_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
UR5E_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
UR5E_ALPHA = (PI / 2, 0.0, 0.0, PI / 2, -PI / 2, 0.0)
UR5E_MASS = (3.761, 8.058, 2.846, 1.37, 1.3, 0.365)
UR5E_COM = ((0.0, -0.02561, 0.00193), (0.2125, 0.0, 0.11336), (0.15, 0.0, 0.0265),
            (0.0, -0.0018, 0.01634), (0.0, 0.0018, 0.01634), (0.0, 0.0, -0.001159))
UR5E_RADIUS = (0.06, 0.06, 0.05, 0.04, 0.04, 0.04)  # our cylinders (m)
UR5E_EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
UR5E_VELOCITY = (PI,) * 6
UR5E_LIMITS = ((-2 * PI, 2 * PI),) * 2 + ((-PI, PI),) + ((-2 * PI, 2 * PI),) * 3
#: a well-conditioned posture (elbow up, wrist down): sigma_min(J) ~ 0.1
UR5E_HOME = (0.0, -1.2, 1.5, -1.87, -1.57, 0.0)

# Kinova Gen3 7-DOF, published DH (Gen3 user guide): alpha, d per joint (a = 0), offsets
# pi on joints 2..7, a base frame turned by pi about x; link masses from the same guide.
GEN3_ALPHA = (PI / 2,) * 6 + (PI,)
GEN3_D = (-(0.1564 + 0.1284), -(0.0054 + 0.0064), -(0.2104 + 0.2104), -(0.0064 + 0.0064),
          -(0.2084 + 0.1059), 0.0, -(0.1059 + 0.0615))
GEN3_OFFSET = (0.0,) + (PI,) * 6
GEN3_MASS = (1.377, 1.164, 1.164, 0.930, 0.678, 0.678, 0.500)
GEN3_RADIUS = (0.05, 0.045, 0.045, 0.04, 0.035, 0.035, 0.035)
GEN3_EFFORT = (39.0,) * 4 + (9.0,) * 3
GEN3_VELOCITY = (1.39,) * 4 + (1.22,) * 3
GEN3_LIMITS = ((-PI, PI), (-2.24, 2.24), (-PI, PI), (-2.57, 2.57), (-PI, PI), (-2.09, 2.09), (-PI, PI))
#: a bent, well-conditioned posture
GEN3_HOME = (0.0, 0.5, 0.0, 1.6, 0.0, 1.0, 0.0)


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _dh(a: float, d: float, alpha: float) -> np.ndarray:
    """Tz(d) Tx(a) Rx(alpha) as a 4x4 transform."""
    T = np.eye(4)
    T[:3, :3] = _rot("x", alpha)
    T[:3, 3] = (a, 0.0, d)
    return T


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r))."""
    p = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    r = math.atan2(R[2, 1], R[2, 2])
    y = math.atan2(R[1, 0], R[0, 0])
    return r, p, y


def _origin(T: np.ndarray) -> str:
    r, p, y = _rpy(T[:3, :3])
    x = T[:3, 3]
    return f'<origin xyz="{x[0]:.6g} {x[1]:.6g} {x[2]:.6g}" rpy="{r:.9g} {p:.9g} {y:.9g}"/>'


def _cylinder_inertia(mass: float, radius: float, axis: np.ndarray, length: float) -> np.ndarray:
    """Inertia (kg m^2) about the centre of a solid cylinder along unit ``axis``."""
    u = axis / np.linalg.norm(axis)
    uu = np.outer(u, u)
    return mass * (3 * radius ** 2 + length ** 2) / 12 * (np.eye(3) - uu) + mass * radius ** 2 / 2 * uu


def _link(name: str, mass: float, com, inertia: np.ndarray) -> str:
    i = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{com[0]:.6g} {com[1]:.6g} {com[2]:.6g}"/>'
            f'<mass value="{mass}"/><inertia ixx="{i[0, 0]:.6g}" iyy="{i[1, 1]:.6g}" izz="{i[2, 2]:.6g}" '
            f'ixy="{i[0, 1]:.6g}" ixz="{i[0, 2]:.6g}" iyz="{i[1, 2]:.6g}"/></inertial></link>')


def _arm(name, fixed, offsets, masses, coms, radii, limits, effort, velocity, base=np.eye(4)) -> str:
    """URDF text: link k (k = 1..n) carries a cylinder from its origin to the next joint's
    origin (``fixed[k]``, a 4x4 in link k), centred at ``coms[k]`` (link frame; None: the
    segment's midpoint); joint k+1 sits at fixed[k] Rz(offsets[k+1])."""
    n = len(masses)
    parts = ['<link name="base_link"/>']
    prev = "base_link"
    for k in range(n):
        seg = fixed[k][:3, 3]
        length = float(np.linalg.norm(seg))
        axis = seg if length > 0.05 else np.array([0.0, 0.0, 1.0])
        length = max(length, 0.05)
        com = seg / 2 if coms[k] is None else coms[k]
        parts.append(_link(f"link{k + 1}", masses[k], com, _cylinder_inertia(masses[k], radii[k], axis, length)))
        origin = (base if k == 0 else fixed[k - 1]) @ _pad(_rot("z", offsets[k]))
        lo, hi = limits[k]
        parts.append(f'<joint name="joint{k + 1}" type="revolute"><parent link="{prev}"/>'
                     f'<child link="link{k + 1}"/>{_origin(origin)}<axis xyz="0 0 1"/>'
                     f'<limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{effort[k]}" velocity="{velocity[k]:.6g}"/>'
                     '</joint>')
        prev = f"link{k + 1}"
    parts.append('<link name="tool0"/>')
    parts.append(f'<joint name="flange" type="fixed"><parent link="{prev}"/><child link="tool0"/>'
                 f'{_origin(fixed[-1])}</joint>')
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n  ' + "\n  ".join(parts) + "\n</robot>\n"


def _pad(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


def ur5e_like_urdf() -> str:
    """URDF text of the UR5e-like arm (6 revolute joints, leaf ``tool0``, no armature)."""
    fixed = [_dh(a, d, al) for a, d, al in zip(UR5E_A, UR5E_D, UR5E_ALPHA)]
    # the published centres of mass are in DH frame i = link frame * fixed[i]
    coms = [tuple((fixed[k] @ np.array([*UR5E_COM[k], 1.0]))[:3]) for k in range(6)]
    return _arm("ur5e_like", fixed, (0.0,) * 6, UR5E_MASS, coms, UR5E_RADIUS, UR5E_LIMITS, UR5E_EFFORT,
                UR5E_VELOCITY)


def gen3_like_urdf() -> str:
    """URDF text of the Kinova-Gen3-like arm (7 revolute joints, leaf ``tool0``, no armature)."""
    fixed = [_dh(0.0, d, al) for d, al in zip(GEN3_D, GEN3_ALPHA)]
    return _arm("gen3_like", fixed, GEN3_OFFSET, GEN3_MASS, (None,) * 7, GEN3_RADIUS, GEN3_LIMITS, GEN3_EFFORT,
                GEN3_VELOCITY, base=_pad(_rot("x", PI)) @ np.diag([1.0, 1.0, 1.0, 1.0]))


def write_all(directory: Path = DATA) -> dict[str, Path]:
    """Write both URDFs into ``directory``; returns {name: path}."""
    out = {}
    for name, text in (("ur5e_like", ur5e_like_urdf()), ("gen3_like", gen3_like_urdf())):
        path = directory / f"{name}.urdf"
        path.write_text(text)
        out[name] = path
    return out


if __name__ == "__main__":
    for p in write_all().values():
        print(p)
