"""The EGM wire boundary: units, YuMi's joint layout (j7 as externalJoints[0]), message
round trips, the field layout abb-robot-client's EGM produces and parses, rejection of
malformed input."""

import math
import socket
import sys
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("abb_robot_client")

from abb_robot_client.egm import egm_pb2  # noqa: E402

from es_impedance.egm.errors import WireError  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.wire import (  # noqa: E402
    YUMI_JOINTS7_LAYOUT,
    YUMI_LAYOUT,
    JointLayout,
    SequenceFilter,
    angles_from_wire,
    angles_to_wire,
    decode_robot_message,
    decode_sensor_message,
    encode_robot_message,
    encode_sensor_message,
    position_from_wire,
    position_to_wire,
    quaternion_from_rotation,
    rotation_from_quaternion,
    wrench_from_wire,
    wrench_to_wire,
)
from es_impedance.exceptions import InvalidInputError  # noqa: E402

finite = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
q7 = st.lists(finite, min_size=7, max_size=7).map(np.array)


def random_rotation(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    Q, R = np.linalg.qr(A)
    Q = Q @ np.diag(np.sign(np.diag(R)))
    return Q if np.linalg.det(Q) > 0 else -Q


# ------------------------------------------------------------------ layout
def test_yumi_layout_puts_j7_in_external_axis():
    # chain order [j1, j2, j7, j3, j4, j5, j6]; value k degrees at YuMi joint k
    q = np.radians([1.0, 2.0, 7.0, 3.0, 4.0, 5.0, 6.0])
    joints, external = angles_to_wire(q, YUMI_LAYOUT)
    assert np.allclose(joints, [1, 2, 3, 4, 5, 6]) and np.allclose(external, [7])
    joints7, ext7 = angles_to_wire(q, YUMI_JOINTS7_LAYOUT)
    assert np.allclose(joints7, [1, 2, 3, 4, 5, 6, 7]) and ext7 == []


@given(q7)
def test_angle_round_trip(q):
    for layout in (YUMI_LAYOUT, YUMI_JOINTS7_LAYOUT):
        j, e = angles_to_wire(q, layout)
        assert np.allclose(np.radians(j), q[list(layout.joints)], atol=1e-12)
        back = angles_from_wire(j, e, layout)
        assert np.allclose(back, q, rtol=0, atol=1e-12)


def test_wrong_counts_and_non_finite_are_wire_errors():
    with pytest.raises(WireError, match="yumi_joints7"):  # 7 + 0 values: names the matching layout
        angles_from_wire([0.0] * 7, [], YUMI_LAYOUT)
    with pytest.raises(WireError, match="expects 6 joints and 1 external"):
        angles_from_wire([0.0] * 6, [], YUMI_LAYOUT)
    with pytest.raises(WireError, match="finite"):
        angles_from_wire([0.0, 0.0, math.nan, 0.0, 0.0, 0.0], [0.0], YUMI_LAYOUT)
    with pytest.raises(InvalidInputError, match="shape"):
        angles_to_wire(np.zeros(6))
    with pytest.raises(InvalidInputError, match="permutation"):
        JointLayout("bad", (0, 1, 1), (2,))


def test_sequence_filter_wraps_and_rejects_old_or_repeated():
    f = SequenceFilter()
    assert f.accept(5) and f.accept(6)
    assert not f.accept(6) and not f.accept(3)
    f.reset()
    assert f.accept(2**32 - 2) and f.accept(2**32 - 1) and f.accept(0) and f.accept(1)
    assert not f.accept(2**32 - 1)


# ------------------------------------------------------------------ Cartesian
@given(st.integers(0, 10_000))
def test_pose_and_wrench_round_trip(seed):
    rng = np.random.default_rng(seed)
    R = random_rotation(seed)
    quat = quaternion_from_rotation(R)
    assert quat[0] >= 0 and abs(np.linalg.norm(quat) - 1) < 1e-12
    assert np.allclose(rotation_from_quaternion(quat), R, atol=1e-12)
    p = rng.normal(size=3)
    assert np.allclose(position_from_wire(position_to_wire(p)), p, atol=1e-15)
    assert np.allclose(position_to_wire(p), 1000 * p)
    w = rng.normal(size=6)
    for frame in ("base", "tool"):
        assert np.allclose(wrench_from_wire(wrench_to_wire(w, frame, R), frame, R), w, atol=1e-12)
    tool = wrench_to_wire(w, "tool", R)
    assert np.allclose(R @ np.array(tool[:3]), w[:3])


def test_non_unit_quaternion_is_rejected():
    with pytest.raises(WireError, match="unit quaternion"):
        rotation_from_quaternion([1.0, 1.0, 0.0, 0.0])


# ------------------------------------------------------------------ messages
def test_robot_message_round_trip_and_field_layout():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 7)
    planned = rng.uniform(-1, 1, 7)
    R = random_rotation(3)
    p = np.array([0.38, -0.2, 0.25])
    force = rng.normal(size=6)
    buf = encode_robot_message(seqno=41, tm=1234, q=q, pose=(p, R), planned_q=planned, force=force,
                               mci_state="running", clock=1700000000.25, convergence_met=False)
    msg = egm_pb2.EgmRobot.FromString(buf)
    assert msg.header.seqno == 41 and msg.header.tm == 1234
    assert msg.header.mtype == egm_pb2.EgmHeader.MSGTYPE_DATA
    assert np.allclose(list(msg.feedBack.joints.joints), np.degrees(q[[0, 1, 3, 4, 5, 6]]))
    assert np.allclose(list(msg.feedBack.externalJoints.joints), np.degrees(q[[2]]))
    assert np.isclose(msg.feedBack.cartesian.pos.x, 380.0)
    assert msg.feedBack.time.sec == 1700000000 and msg.feedBack.time.usec == 250000
    assert msg.motorState.state == egm_pb2.EgmMotorState.MOTORS_ON
    assert msg.rapidExecState.state == egm_pb2.EgmRapidCtrlExecState.RAPID_RUNNING
    assert msg.mciState.state == egm_pb2.EgmMCIState.MCI_RUNNING
    fb = decode_robot_message(buf)
    assert fb.seqno == 41 and fb.tm == 1234 and fb.motors_on and fb.rapid_running and fb.mci_state == "running"
    assert np.allclose(fb.q, q, atol=1e-12) and np.allclose(fb.planned_q, planned, atol=1e-12)
    assert np.allclose(fb.pose[0], p) and np.allclose(fb.pose[1], R, atol=1e-12)
    assert np.allclose(fb.force, force) and fb.convergence_met is False and fb.qdot is None


def test_sensor_message_round_trip():
    q, qd = np.linspace(-1, 1, 7), np.linspace(0.5, -0.5, 7)
    cmd = decode_sensor_message(encode_sensor_message(7, q, qd))
    assert cmd.seqno == 7 and cmd.mtype == "MSGTYPE_CORRECTION"
    assert np.allclose(cmd.q_ref, q, atol=1e-12) and np.allclose(cmd.qd_ref, qd, atol=1e-12)
    cmd = decode_sensor_message(encode_sensor_message(8, q))
    assert cmd.qd_ref is None


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: b"\xff\xff\xff\xff garbage", "undecodable"),
        (lambda: egm_pb2.EgmRobot().SerializeToString(), "seqno"),
        (lambda: _robot_without_feedback(), "feedBack"),
        (lambda: _robot_with_joints(6, 0), "expects 6 joints and 1 external"),
        (lambda: _robot_with_type("MSGTYPE_CORRECTION"), "expected MSGTYPE_DATA .* got MSGTYPE_CORRECTION"),
        (lambda: _robot_with_type("MSGTYPE_COMMAND"), "got MSGTYPE_COMMAND"),
        (lambda: _robot_with_type(None), "got MSGTYPE_UNDEFINED"),
        (lambda: encode_robot_message(seqno=1, q=np.zeros(7))[:-3], None),
    ],
)
def test_malformed_robot_messages_raise_wire_error(make, match):
    with pytest.raises(WireError, match=match):
        decode_robot_message(make())


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field, index", [("joints", 2), ("externalJoints", 0)])
def test_robot_decoder_rejects_non_finite_joints(field, index, value):
    """The decoder's own defence (the loop checks the joints again, which hid its removal
    from every test but the randomised fuzz test): a well-formed EgmRobot with one NaN or
    +-inf measured joint (6 arm joints or the external one) is a WireError naming the
    field, as bytes and as a message; a non-finite *planned* joint only drops the planned
    joints. Fails when the finiteness check of the decoded joints is removed."""
    m = egm_pb2.EgmRobot()
    m.ParseFromString(encode_robot_message(seqno=3, q=np.full(7, 0.25), planned_q=np.full(7, 0.5)))
    getattr(m.feedBack, field).joints[index] = value
    for msg in (m.SerializeToString(), m):
        with pytest.raises(WireError, match=r"feedBack\.joints: expected finite joint values"):
            decode_robot_message(msg)
    m.ParseFromString(encode_robot_message(seqno=4, q=np.full(7, 0.25), planned_q=np.full(7, 0.5)))
    getattr(m.planned, field).joints[index] = value
    fb = decode_robot_message(m.SerializeToString())
    assert fb.planned_q is None and np.allclose(fb.q, 0.25, atol=1e-12)


def _robot_without_feedback():
    m = egm_pb2.EgmRobot()
    m.header.seqno = 3
    m.header.mtype = egm_pb2.EgmHeader.MSGTYPE_DATA
    return m.SerializeToString()


def _robot_with_type(mtype):
    """A complete, valid-looking EgmRobot whose header says it is not feedback."""
    m = egm_pb2.EgmRobot()
    m.ParseFromString(encode_robot_message(seqno=3, q=np.zeros(7)))
    if mtype is None:
        m.header.ClearField("mtype")
    else:
        m.header.mtype = getattr(egm_pb2.EgmHeader, mtype)
    return m.SerializeToString()


def _robot_with_joints(n, n_ext):
    m = egm_pb2.EgmRobot()
    m.header.seqno = 3
    m.header.mtype = egm_pb2.EgmHeader.MSGTYPE_DATA
    m.feedBack.joints.joints.extend([0.0] * n)
    m.feedBack.externalJoints.joints.extend([0.0] * n_ext)
    return m.SerializeToString()


def test_sensor_decoder_rejects_wrong_type_and_missing_joints():
    m = egm_pb2.EgmSensor()
    m.header.seqno = 1
    m.header.mtype = egm_pb2.EgmHeader.MSGTYPE_DATA
    m.planned.joints.joints.extend([0.0] * 6)
    m.planned.externalJoints.joints.append(0.0)
    with pytest.raises(WireError, match="MSGTYPE_CORRECTION"):
        decode_sensor_message(m.SerializeToString())
    m.header.mtype = egm_pb2.EgmHeader.MSGTYPE_CORRECTION
    m.ClearField("planned")
    with pytest.raises(WireError, match="planned.joints"):
        decode_sensor_message(m.SerializeToString())


@given(st.binary(max_size=200))
def test_decoders_never_fail_other_than_wire_error(data):
    for decode in (decode_robot_message, decode_sensor_message):
        try:
            decode(data)
        except WireError:
            pass


# ------------------------------------------------------------------ the library on the wire
def test_library_send_and_receive_use_the_yumi_layout():
    """EGMSession (abb_robot_client.egm.EGM underneath) parses an EgmRobot into SI chain
    order and sends EgmSensor corrections with j7 in externalJoints, deg and deg/s,
    MSGTYPE_CORRECTION and increasing sequence numbers."""
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(2.0)
    try:
        with EGMSession(0, host="127.0.0.1") as session:
            assert session.host == "127.0.0.1" and session.port > 0
            q = np.radians([10.0, -20.0, 70.0, 30.0, -40.0, 50.0, -60.0])
            assert not session.send_reference(q, np.zeros(7))  # no robot address yet
            robot.sendto(encode_robot_message(seqno=1, tm=4, q=q), ("127.0.0.1", session.port))
            fb = session.receive(timeout=2.0)
            assert fb is not None and np.allclose(fb.q, q, atol=1e-12)
            assert session.robot_address == robot.getsockname()
            seqnos = []
            for k in range(3):
                qd = 0.1 * (k + 1) * np.arange(1.0, 8.0)
                assert session.send_reference(q, qd)
                data, _ = robot.recvfrom(65536)
                msg = egm_pb2.EgmSensor.FromString(data)
                assert msg.header.mtype == egm_pb2.EgmHeader.MSGTYPE_CORRECTION
                assert np.allclose(list(msg.planned.joints.joints), [10, -20, 30, -40, 50, -60])
                assert np.allclose(list(msg.planned.externalJoints.joints), [70])
                assert np.allclose(list(msg.speedRef.joints.joints), np.degrees(qd[[0, 1, 3, 4, 5, 6]]))
                assert np.allclose(list(msg.speedRef.externalJoints.joints), [np.degrees(qd[2])])
                seqnos.append(msg.header.seqno)
            assert seqnos == sorted(set(seqnos)) and session.last_sent_seqno == seqnos[-1]
    finally:
        robot.close()


@pytest.mark.parametrize("busy_wait", [False, True])
def test_receive_waits_blocking_or_polling(busy_wait):
    """Both waiting modes deliver the packet and time out (None) without one."""
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    try:
        with EGMSession(0, host="127.0.0.1", busy_wait=busy_wait) as session:
            t0 = time.perf_counter()
            assert session.receive(timeout=0.02) is None
            assert time.perf_counter() - t0 >= 0.02
            q = np.radians([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
            robot.sendto(encode_robot_message(seqno=1, tm=4, q=q), ("127.0.0.1", session.port))
            fb = session.receive(timeout=2.0)
            assert fb is not None and np.allclose(fb.q, q, atol=1e-12)
    finally:
        robot.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel receive stamps are Linux-only here")
def test_kernel_arrival_stamp_is_recorded():
    """The session reads the kernel's arrival stamp of each packet: it lies between the
    send and the read, on the time.time() clock."""
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    try:
        with EGMSession(0, host="127.0.0.1") as session:
            t_send = time.time()
            robot.sendto(encode_robot_message(seqno=1, tm=4, q=np.zeros(7)), ("127.0.0.1", session.port))
            time.sleep(0.05)
            fb = session.receive(timeout=1.0)
            t_read = time.time()
            assert fb is not None and session.last_arrival is not None
            assert t_send - 1e-3 <= session.last_arrival <= t_send + 0.02 < t_read
    finally:
        robot.close()
