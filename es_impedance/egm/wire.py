"""The EGM wire boundary: the one place where units and joint order are converted.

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

Protobuf messages are the ``egm_pb2`` module that abb-robot-client bundles (its compiled
``egm.proto``); nothing here hand-rolls the encoding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import InvalidInputError
from .errors import WireError

__all__ = [
    "DEG_PER_RAD",
    "JointLayout",
    "YUMI_LAYOUT",
    "YUMI_JOINTS7_LAYOUT",
    "LAYOUTS",
    "layout_from_name",
    "angles_to_wire",
    "angles_from_wire",
    "position_to_wire",
    "position_from_wire",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "wrench_from_wire",
    "wrench_to_wire",
    "Feedback",
    "SensorCommand",
    "SequenceFilter",
    "MCI_STATES",
    "decode_robot_message",
    "encode_robot_message",
    "decode_sensor_message",
    "encode_sensor_message",
    "protobuf_module",
]

DEG_PER_RAD = 180.0 / math.pi
_RAD_PER_DEG = math.pi / 180.0
_UINT32 = 1 << 32
MCI_STATES = ("undefined", "error", "stopped", "running")


_PB = None


def protobuf_module():
    """The compiled EGM protobuf module bundled with abb-robot-client."""
    global _PB
    if _PB is None:
        try:
            from abb_robot_client.egm import egm_pb2 as pb
        except ImportError as exc:  # pragma: no cover - exercised only without the extra
            raise ImportError(
                "es_impedance.egm needs abb-robot-client (it bundles the compiled EGM protobuf): "
                "pip install 'es_impedance[egm]'"
            ) from exc
        _PB = pb
    return _PB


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


def _vector(values, name: str, n: int, error=InvalidInputError) -> np.ndarray:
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
    arr = _vector(values, name, layout.nq) * DEG_PER_RAD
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
    return _vector(p, "position", 3) * 1000.0


def position_from_wire(p_mm) -> np.ndarray:
    """mm -> m."""
    return _vector(p_mm, "position", 3, WireError) / 1000.0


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
    w = _vector(force, "measuredForce.force", 6, WireError)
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
    w = _vector(wrench, "wrench", 6)
    if frame == "tool":
        if R_tool is None:
            raise InvalidInputError("R_tool: a tool-frame wrench needs the tool orientation (3, 3)")
        R = np.asarray(R_tool, dtype=np.float64)
        w = np.concatenate([R.T @ w[:3], R.T @ w[3:]])
    elif frame != "base":
        raise InvalidInputError(f"frame: expected 'base' or 'tool', got {frame!r}")
    return [float(v) for v in w]


# ---------------------------------------------------------------------- messages
@dataclass
class Feedback:
    """One robot state in SI units and chain order (an EgmRobot message, or a simulator's
    state for the torque interface).

    q (rad); qdot (rad/s, None on EGM: EgmRobot carries no joint speeds); pose: tool
    (p (m), R) from ``feedBack.cartesian`` or None; force: the raw measuredForce values
    (N, N m, in the wire's frame) when a sensor reports one (fcActive), else None;
    planned_q: the robot's planned joints (rad) or None; seqno / tm: header fields
    (tm in ms); received: the local monotonic time of arrival (s).
    """

    q: np.ndarray
    qdot: np.ndarray | None = None
    seqno: int | None = None
    tm: int | None = None
    pose: tuple[np.ndarray, np.ndarray] | None = None
    force: np.ndarray | None = None
    planned_q: np.ndarray | None = None
    motors_on: bool | None = None
    rapid_running: bool | None = None
    mci_state: str | None = None
    convergence_met: bool | None = None
    received: float = 0.0
    wrench: np.ndarray | None = field(default=None, repr=False)  # base-frame wrench (sim transports)


@dataclass(frozen=True)
class SensorCommand:
    """An EgmSensor correction in SI units: q_ref (rad), qd_ref (rad/s, None when the
    message has no speedRef), seqno, message type name."""

    seqno: int
    mtype: str
    q_ref: np.ndarray
    qd_ref: np.ndarray | None


class SequenceFilter:
    """Accepts increasing uint32 sequence numbers (modulo 2**32: s is newer than the last
    accepted one when 0 < (s - last) mod 2**32 < 2**31) that advance by at most
    ``max_jump``; duplicates and older numbers are rejected.

    A larger jump (a forged or corrupted number, or a robot that restarted its count) is
    not trusted on one packet: the filter resynchronises to the new numbering only when
    ``resync_after`` consecutive packets agree with it (each at most ``max_jump`` past the
    previous one of the candidate run). Until then the old numbering keeps being
    accepted, so one packet with seqno + 2**31 - 1 can neither take the session over nor
    make every genuine packet after it look old. ``max_jump=None``: no jump limit.
    """

    def __init__(self, max_jump: int | None = 25, resync_after: int = 3) -> None:
        if max_jump is not None and (isinstance(max_jump, bool) or not isinstance(max_jump, (int, np.integer))
                                     or not 1 <= max_jump < (_UINT32 >> 1)):
            raise InvalidInputError(f"max_jump: expected an integer in 1..2**31-1 or None, got {max_jump!r}")
        if isinstance(resync_after, bool) or not isinstance(resync_after, (int, np.integer)) or resync_after < 1:
            raise InvalidInputError(f"resync_after: expected an integer >= 1, got {resync_after!r}")
        self.max_jump = None if max_jump is None else int(max_jump)
        self.resync_after = int(resync_after)
        self.last: int | None = None
        self._candidate: int | None = None  # last seqno of a run of agreeing jumped packets
        self._run = 0
        self.resyncs = 0

    def reset(self) -> None:
        self.last = None
        self._candidate = None
        self._run = 0

    def _follows(self, seqno: int, last: int) -> bool:
        d = (seqno - last) % _UINT32
        limit = (_UINT32 >> 1) if self.max_jump is None else self.max_jump + 1
        return 0 < d < limit

    def newer(self, seqno: int) -> bool:
        """Would ``seqno`` be accepted as the next packet of the current numbering?"""
        return self.last is None or self._follows(int(seqno) % _UINT32, self.last)

    def accept(self, seqno: int) -> bool:
        s = int(seqno) % _UINT32
        if self.newer(s):
            self.last = s
            self._candidate, self._run = None, 0
            return True
        if self.max_jump is None or (s - self.last) % _UINT32 == 0:
            return False  # an older number or a duplicate
        # a jump (forward beyond max_jump, or backward): a candidate numbering
        if self._candidate is not None and self._follows(s, self._candidate):
            self._run += 1
        else:
            self._run = 1
        self._candidate = s
        if self._run >= self.resync_after:
            self.last = s
            self._candidate, self._run = None, 0
            self.resyncs += 1
            return True
        return False


def _parse(buf, cls, what: str):
    pb = protobuf_module()
    msg = getattr(pb, cls)()
    try:
        msg.ParseFromString(bytes(buf))
    except Exception as exc:  # google.protobuf.message.DecodeError and upb variants
        raise WireError(f"{what}: undecodable bytes ({len(buf)} B): {exc}") from None
    return msg


def decode_robot_message(msg, layout: JointLayout = YUMI_LAYOUT, received: float = 0.0, *,
                         planned: bool = True) -> Feedback:
    """EgmRobot (message or serialized bytes) -> :class:`Feedback` in SI units.

    Requires a header with a sequence number and ``feedBack.joints`` matching ``layout``;
    raises WireError otherwise (malformed messages are rejected, never half-used).
    ``planned=False`` skips the planned joints (a control loop does not need them)."""
    pb = protobuf_module()
    if isinstance(msg, (bytes, bytearray, memoryview)):
        msg = _parse(msg, "EgmRobot", "EgmRobot")
    if not msg.HasField("header") or not msg.header.HasField("seqno"):
        raise WireError("EgmRobot.header.seqno: expected a sequence number, got none")
    if msg.header.mtype != pb.EgmHeader.MSGTYPE_DATA:
        mtype = pb.EgmHeader.MessageType.Name(msg.header.mtype) if msg.header.mtype in (0, 1, 2, 3, 4) else msg.header.mtype
        raise WireError(f"EgmRobot.header.mtype: expected MSGTYPE_DATA (robot feedback), got {mtype}")
    if not msg.HasField("feedBack") or not msg.feedBack.HasField("joints"):
        raise WireError("EgmRobot.feedBack.joints: expected the measured joints, got none")
    fb = msg.feedBack
    q = angles_from_wire(fb.joints.joints, fb.externalJoints.joints, layout, "feedBack.joints")
    pose = None
    if fb.HasField("cartesian") and fb.cartesian.HasField("pos") and fb.cartesian.HasField("orient"):
        pos, o = fb.cartesian.pos, fb.cartesian.orient
        pose = (position_from_wire((pos.x, pos.y, pos.z)), rotation_from_quaternion((o.u0, o.u1, o.u2, o.u3)))
    planned_q = None
    if planned and msg.HasField("planned") and msg.planned.HasField("joints"):
        try:
            planned_q = angles_from_wire(msg.planned.joints.joints, msg.planned.externalJoints.joints, layout,
                                       "planned.joints")
        except WireError:
            planned_q = None
    force = None
    if msg.HasField("measuredForce"):
        mf = msg.measuredForce
        active = mf.fcActive if mf.HasField("fcActive") else True
        if active and len(mf.force):
            force = _vector(list(mf.force), "measuredForce.force", 6, WireError)
    motors = rapid = mci = conv = None
    if msg.HasField("motorState"):
        motors = msg.motorState.state == pb.EgmMotorState.MOTORS_ON
    if msg.HasField("rapidExecState"):
        rapid = msg.rapidExecState.state == pb.EgmRapidCtrlExecState.RAPID_RUNNING
    if msg.HasField("mciState"):
        mci = MCI_STATES[int(msg.mciState.state)] if 0 <= int(msg.mciState.state) < 4 else "undefined"
    if msg.HasField("mciConvergenceMet"):
        conv = bool(msg.mciConvergenceMet)
    return Feedback(
        q=q,
        seqno=int(msg.header.seqno),
        tm=int(msg.header.tm) if msg.header.HasField("tm") else None,
        pose=pose,
        force=force,
        planned_q=planned_q,
        motors_on=motors,
        rapid_running=rapid,
        mci_state=mci,
        convergence_met=conv,
        received=received,
    )


def encode_robot_message(
    *,
    seqno: int,
    q,
    layout: JointLayout = YUMI_LAYOUT,
    tm: int | None = None,
    pose=None,
    planned_q=None,
    force=None,
    motors_on: bool = True,
    rapid_running: bool = True,
    mci_state: str = "running",
    convergence_met: bool | None = None,
    clock: float | None = None,
    utilization: float | None = None,
) -> bytes:
    """SI state -> serialized EgmRobot, as a controller sends it (header MSGTYPE_DATA with
    seqno and tm; feedBack joints / externalJoints / cartesian / time; planned joints;
    motor, MCI and RAPID state; measuredForce when ``force`` is given)."""
    pb = protobuf_module()
    m = pb.EgmRobot()
    m.header.seqno = int(seqno) % _UINT32
    if tm is not None:
        m.header.tm = int(tm) % _UINT32
    m.header.mtype = pb.EgmHeader.MSGTYPE_DATA
    j, e = angles_to_wire(q, layout)
    m.feedBack.joints.joints.extend(j)
    if e:
        m.feedBack.externalJoints.joints.extend(e)
    if pose is not None:
        p_mm = position_to_wire(pose[0])
        quat = quaternion_from_rotation(pose[1])
        c = m.feedBack.cartesian
        c.pos.x, c.pos.y, c.pos.z = (float(v) for v in p_mm)
        c.orient.u0, c.orient.u1, c.orient.u2, c.orient.u3 = (float(v) for v in quat)
    if clock is not None:
        sec = int(clock)
        m.feedBack.time.sec = sec
        m.feedBack.time.usec = int(round((clock - sec) * 1e6)) % 1000000
    if planned_q is not None:
        pj, pe = angles_to_wire(planned_q, layout, "planned_q")
        m.planned.joints.joints.extend(pj)
        if pe:
            m.planned.externalJoints.joints.extend(pe)
    m.motorState.state = pb.EgmMotorState.MOTORS_ON if motors_on else pb.EgmMotorState.MOTORS_OFF
    m.mciState.state = MCI_STATES.index(mci_state)
    if convergence_met is not None:
        m.mciConvergenceMet = bool(convergence_met)
    m.rapidExecState.state = (
        pb.EgmRapidCtrlExecState.RAPID_RUNNING if rapid_running else pb.EgmRapidCtrlExecState.RAPID_STOPPED
    )
    if force is not None:
        m.measuredForce.fcActive = True
        m.measuredForce.force.extend([float(v) for v in _vector(force, "force", 6)])
    if utilization is not None:
        m.utilizationRate = float(utilization)
    return m.SerializeToString()


def decode_sensor_message(buf, layout: JointLayout = YUMI_LAYOUT) -> SensorCommand:
    """Serialized EgmSensor (what the PC sends) -> :class:`SensorCommand` in SI units.

    Requires MSGTYPE_CORRECTION with a sequence number and ``planned.joints`` matching the
    layout; ``speedRef`` is optional but, when present, must match the layout too."""
    pb = protobuf_module()
    msg = _parse(buf, "EgmSensor", "EgmSensor")
    if not msg.HasField("header") or not msg.header.HasField("seqno"):
        raise WireError("EgmSensor.header.seqno: expected a sequence number, got none")
    mtype = pb.EgmHeader.MessageType.Name(msg.header.mtype)
    if msg.header.mtype != pb.EgmHeader.MSGTYPE_CORRECTION:
        raise WireError(f"EgmSensor.header.mtype: expected MSGTYPE_CORRECTION, got {mtype}")
    if not msg.HasField("planned") or not msg.planned.HasField("joints"):
        raise WireError("EgmSensor.planned.joints: expected joint references, got none")
    q_ref = angles_from_wire(msg.planned.joints.joints, msg.planned.externalJoints.joints, layout, "planned.joints")
    qd_ref = None
    if msg.HasField("speedRef") and msg.speedRef.HasField("joints"):
        qd_ref = angles_from_wire(msg.speedRef.joints.joints, msg.speedRef.externalJoints.joints, layout,
                                  "speedRef.joints")
    return SensorCommand(int(msg.header.seqno), mtype, q_ref, qd_ref)


def encode_sensor_message(seqno: int, q_ref, qd_ref=None, layout: JointLayout = YUMI_LAYOUT) -> bytes:
    """SI references -> serialized EgmSensor correction (the field layout
    ``abb_robot_client.egm.EGM.send_to_robot`` produces; used by tests and tools that
    need a correction without a session)."""
    pb = protobuf_module()
    m = pb.EgmSensor()
    m.header.mtype = pb.EgmHeader.MSGTYPE_CORRECTION
    m.header.seqno = int(seqno) % _UINT32
    j, e = angles_to_wire(q_ref, layout, "q_ref")
    m.planned.joints.joints.extend(j)
    if e:
        m.planned.externalJoints.joints.extend(e)
    if qd_ref is not None:
        sj, se = angles_to_wire(qd_ref, layout, "qd_ref")
        m.speedRef.joints.joints.extend(sj)
        if se:
            m.speedRef.externalJoints.joints.extend(se)
    return m.SerializeToString()
