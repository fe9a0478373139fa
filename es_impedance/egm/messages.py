"""EGM messages: EgmRobot (the robot's feedback) and EgmSensor (the PC's correction)
encoded and decoded, in SI units and chain order on this side (see :mod:`.conversions`).

Protobuf messages are the ``egm_pb2`` module that abb-robot-client bundles (its compiled
``egm.proto``); nothing here hand-rolls the encoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .conversions import (YUMI_LAYOUT, JointLayout, checked_vector, angles_from_wire, angles_to_wire, position_from_wire,
                          position_to_wire, quaternion_from_rotation, rotation_from_quaternion)
from .errors import WireError
from .sequence import UINT32

__all__ = ["Feedback", "SensorCommand", "MCI_STATES", "decode_robot_message", "encode_robot_message",
           "decode_sensor_message", "encode_sensor_message", "protobuf_module"]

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
            try:
                force = checked_vector(list(mf.force), "measuredForce.force", 6, WireError)
            except WireError as exc:
                raise WireError(str(exc), field="measuredForce") from None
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
    m.header.seqno = int(seqno) % UINT32
    if tm is not None:
        m.header.tm = int(tm) % UINT32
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
        m.measuredForce.force.extend([float(v) for v in checked_vector(force, "force", 6)])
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
    m.header.seqno = int(seqno) % UINT32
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
