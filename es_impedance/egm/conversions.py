"""SI <-> ABB units and joint order: the one place where they are converted.

Inside es_impedance everything is SI and in the robot model's chain order; on the EGM
wire everything is in ABB's units and ABB's axis numbering:

    quantity            inside (SI)              on the wire
    joint angle         rad                      deg
    joint speed         rad/s                    deg/s
    position            m                        mm
    orientation         rotation matrix R        unit quaternion (u0, u1, u2, u3) = (w, x, y, z)
    force, moment       N, N m                   N, N m (EgmMeasuredForce.force = [Fx Fy Fz Mx My Mz])
    time                s                        header.tm in ms (uint32), EgmClock sec + usec

Joint order. The YuMi model's chain is body -> j1 -> j2 -> j7 -> j3 -> j4 -> j5 -> j6
(YuMi's joint 7 sits between joints 2 and 3), so the SI vector is
q = [j1, j2, j7, j3, j4, j5, j6]. EGM treats each YuMi arm as a 6-axis robot plus one
additional axis: ``joints`` carries [j1, j2, j3, j4, j5, j6] and ``externalJoints[0]``
carries j7. A :class:`JointLayout` states which chain indices go in which field, in wire
order; :data:`YUMI_LAYOUT` is that default. Controllers that report all seven axes in
``joints`` (the client library notes the array "can hold 6 or 7 values") can use
:data:`YUMI_JOINTS7_LAYOUT` (ABB axis numbers j1..j7 in ``joints``); check which one your
controller sends before moving (jog joint 7 alone and watch which wire index changes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidInputError
from .errors import WireError

__all__ = ["checked_vector", "DEG_PER_RAD", "JointLayout", "YUMI_LAYOUT", "YUMI_JOINTS7_LAYOUT", "LAYOUTS", "layout_from_name",
           "angles_to_wire", "angles_from_wire", "position_to_wire", "position_from_wire",
           "quaternion_from_rotation", "rotation_from_quaternion", "wrench_from_wire", "wrench_to_wire"]

DEG_PER_RAD = 180.0 / math.pi
_RAD_PER_DEG = math.pi / 180.0


# ---------------------------------------------------------------------- joint layout
@dataclass(frozen=True)
class JointLayout:
    """Where each joint of the SI chain vector travels on the wire.

    joints: chain indices carried in ``EgmJoints.joints``, in wire order.
    external: chain indices carried in ``externalJoints.joints``, in wire order.
    Together they are a permutation of range(nq).
    """

    name: str
    joints: tuple[int, ...]
    external: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        idx = tuple(self.joints) + tuple(self.external)
        if sorted(idx) != list(range(len(idx))) or not idx:
            raise InvalidInputError(
                f"layout {self.name!r}: joints + external must be a permutation of range(nq), got "
                f"joints={self.joints}, external={self.external}"
            )
        # wire position of each chain index, and chain index of each wire position, for
        # the per-cycle conversions (frozen dataclass: not fields, not compared)
        chain_from_wire = [0] * len(idx)
        for k, i in enumerate(idx):
            chain_from_wire[i] = k
        object.__setattr__(self, "_wire_index", np.array(idx, dtype=np.intp))
        object.__setattr__(self, "_chain_index", tuple(chain_from_wire))

    @property
    def nq(self) -> int:
        return len(self.joints) + len(self.external)


YUMI_LAYOUT = JointLayout("yumi", joints=(0, 1, 3, 4, 5, 6), external=(2,))
YUMI_JOINTS7_LAYOUT = JointLayout("yumi_joints7", joints=(0, 1, 3, 4, 5, 6, 2), external=())
LAYOUTS = {lay.name: lay for lay in (YUMI_LAYOUT, YUMI_JOINTS7_LAYOUT)}


def layout_from_name(name) -> JointLayout:
    if isinstance(name, JointLayout):
        return name
    if name not in LAYOUTS:
        raise InvalidInputError(f"layout: expected one of {sorted(LAYOUTS)} or a JointLayout, got {name!r}")
    return LAYOUTS[name]


def checked_vector(values, name: str, n: int, error=InvalidInputError) -> np.ndarray:
    """``values`` as a float64 array of shape (n,) with finite entries; else ``error``
    (InvalidInputError for arguments, WireError for packet fields) naming ``name``."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected {n} real numbers, got {type(values).__name__}") from None
    if arr.shape != (n,):
        raise error(f"{name}: expected {n} values (shape ({n},)), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise error(f"{name}: expected finite values, got {arr[i]} at index {i}")
    return arr


def angles_to_wire(values, layout: JointLayout = YUMI_LAYOUT, name: str = "q") -> tuple[list[float], list[float]]:
    """SI chain vector (rad or rad/s, shape (nq,)) -> (joints, external) in deg or deg/s,
    each a list in wire order."""
    arr = checked_vector(values, name, layout.nq) * DEG_PER_RAD
    wire = arr[layout._wire_index].tolist()
    nj = len(layout.joints)
    return wire[:nj], wire[nj:]


def angles_from_wire(joints, external=(), layout: JointLayout = YUMI_LAYOUT, name: str = "joints") -> np.ndarray:
    """(joints, external) in deg or deg/s, wire order -> SI chain vector (rad or rad/s).

    Raises WireError when a count does not match the layout or a value is not finite."""
    j = list(joints)  # list() first: much faster than numpy on protobuf repeated fields
    e = list(external)
    if len(j) != len(layout.joints) or len(e) != len(layout.external):
        hint = ""
        if len(j) + len(e) == layout.nq:
            other = [lay.name for lay in LAYOUTS.values() if (len(lay.joints), len(lay.external)) == (len(j), len(e))]
            hint = f" (layout {other[0]!r} matches these counts)" if other else ""
        raise WireError(
            f"{name}: layout {layout.name!r} expects {len(layout.joints)} joints and "
            f"{len(layout.external)} external joints, got {len(j)} and {len(e)}{hint}"
        )
    wire = j + e
    try:
        out = np.array([wire[k] for k in layout._chain_index], dtype=np.float64)
    except (TypeError, ValueError):
        raise WireError(f"{name}: expected real joint values, got joints={j} external={e}") from None
    if not all(map(math.isfinite, wire)):
        raise WireError(f"{name}: expected finite joint values, got joints={j} external={e}")
    out *= _RAD_PER_DEG
    return out


# ---------------------------------------------------------------------- Cartesian
def position_to_wire(p) -> np.ndarray:
    """m -> mm."""
    return checked_vector(p, "position", 3) * 1000.0


def position_from_wire(p_mm) -> np.ndarray:
    """mm -> m."""
    return checked_vector(p_mm, "position", 3, WireError) / 1000.0


def quaternion_from_rotation(R) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise InvalidInputError(f"R: expected a finite rotation matrix (3, 3), got shape {R.shape}")
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_from_quaternion(quat) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> rotation matrix. Raises WireError if |quat| is not
    within 1e-3 of 1 (EGM sends unit quaternions; anything else is a corrupt message)."""
    try:
        w, x, y, z = map(float, quat)
    except (TypeError, ValueError):
        raise WireError(f"orient: expected 4 real numbers (u0..u3), got {quat!r}") from None
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not abs(n - 1.0) <= 1e-3:  # also rejects NaN
        raise WireError(f"orient: expected a unit quaternion (u0..u3), got norm {n:.6g}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def wrench_from_wire(force, frame: str = "base", R_tool=None) -> np.ndarray:
    """EgmMeasuredForce.force [Fx Fy Fz Mx My Mz] (N, N m) -> wrench [f; m] in the base
    frame, acting ON the tool BY the environment, about the tool point.

    frame: "base" (the wire values are already in base axes) or "tool" (in tool axes;
    rotated by R_tool, the tool orientation in the base frame)."""
    w = checked_vector(force, "measuredForce.force", 6, WireError)
    if frame == "base":
        return w
    if frame == "tool":
        if R_tool is None:
            raise InvalidInputError("R_tool: a tool-frame wrench needs the tool orientation (3, 3)")
        R = np.asarray(R_tool, dtype=np.float64)
        return np.concatenate([R @ w[:3], R @ w[3:]])
    raise InvalidInputError(f"frame: expected 'base' or 'tool', got {frame!r}")


def wrench_to_wire(wrench, frame: str = "base", R_tool=None) -> list[float]:
    """Inverse of :func:`wrench_from_wire`."""
    w = checked_vector(wrench, "wrench", 6)
    if frame == "tool":
        if R_tool is None:
            raise InvalidInputError("R_tool: a tool-frame wrench needs the tool orientation (3, 3)")
        R = np.asarray(R_tool, dtype=np.float64)
        w = np.concatenate([R.T @ w[:3], R.T @ w[3:]])
    elif frame != "base":
        raise InvalidInputError(f"frame: expected 'base' or 'tool', got {frame!r}")
    return [float(v) for v in w]
