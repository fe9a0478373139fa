"""Seeded, bounded fuzzing in CI (seconds): the EGM decoder, the session's filters (over
UDP on 127.0.0.1) and the policy-file loader. Each input either decodes / loads to
something valid or raises the module's own error, never anything else."""

import socket
import time

import numpy as np
import pytest

pytest.importorskip("abb_robot_client")

import es_impedance as es  # noqa: E402
from es_impedance.egm.errors import WireError  # noqa: E402
from es_impedance.egm.plausibility import FeedbackGate  # noqa: E402
from es_impedance.egm.safety import SafetyConfig  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.wire import Feedback, SequenceFilter, decode_robot_message, encode_robot_message, protobuf_module  # noqa: E402


def _valid(rng, seqno):
    q = np.radians(rng.uniform(-150, 150, 7))
    return encode_robot_message(seqno=seqno, tm=seqno * 4, q=q, force=rng.normal(0, 5, 6) if seqno % 3 else None,
                                planned_q=q, pose=(rng.normal(0, 0.3, 3), np.eye(3)))


def _mutations(rng, n):
    """n hostile byte strings: random bytes, truncations, bit flips, byte splices and
    field-level edits (non-finite joints, wrong counts, other message types)."""
    pb = protobuf_module()
    out = []
    for k in range(n):
        base = _valid(rng, int(rng.integers(0, 2**32)))
        kind = k % 6
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(0, 300))))
        elif kind == 1:
            out.append(base[: int(rng.integers(0, len(base)))])
        elif kind == 2:
            b = bytearray(base)
            for _ in range(int(rng.integers(1, 6))):
                b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
            out.append(bytes(b))
        elif kind == 3:
            i = int(rng.integers(0, len(base)))
            out.append(base[:i] + rng.bytes(int(rng.integers(1, 20))) + base[i:])
        else:
            m = pb.EgmRobot()
            m.ParseFromString(base)
            edit = int(rng.integers(0, 6))
            if edit == 0:
                m.feedBack.joints.joints[int(rng.integers(0, 6))] = float(rng.choice([np.nan, np.inf, -np.inf]))
            elif edit == 1:
                m.feedBack.joints.joints.append(1.0)
            elif edit == 2:
                m.header.mtype = int(rng.choice([0, 1, 3, 4]))
            elif edit == 3:
                m.ClearField("header")
            elif edit == 4:
                m.feedBack.cartesian.orient.u0 = float(rng.normal() * 10)
            else:
                m.measuredForce.fcActive = True
                m.measuredForce.ClearField("force")
                m.measuredForce.force.extend([float("nan")] + [0.0] * 5)
            out.append(m.SerializeToString())
    return out


def test_decoder_only_ever_raises_wire_error():
    rng = np.random.default_rng(20261216)
    valid = 0
    for data in _mutations(rng, 3000):
        try:
            fb = decode_robot_message(data)
        except WireError:
            continue
        valid += 1
        assert fb.q.shape == (7,) and np.isfinite(fb.q).all()
        assert fb.force is None or (fb.force.shape == (6,) and np.isfinite(fb.force).all())
        assert fb.pose is None or (np.isfinite(fb.pose[0]).all() and np.isfinite(fb.pose[1]).all())
    assert 0 < valid < 3000  # some flips land in values and still decode: fine, they are finite


def test_sequence_filter_and_gate_hold_under_a_seeded_hostile_stream():
    """A genuine stream (seqno +1, joints moving slowly) interleaved with forgeries
    (random seqnos, random joints): the genuine stream is never lost for more than
    resync_after packets and every accepted state moved plausibly."""
    arm = es.load_robot("yumi_right")
    rng = np.random.default_rng(7)
    s = SafetyConfig().resolved(arm)
    f, gate = SequenceFilter(), FeedbackGate(s, arm.velocity_limit)
    q, seq, t = arm.q_home.copy(), 1000, 0.0
    gate.commit(Feedback(q=q.copy(), seqno=seq, received=t))
    f.accept(seq)
    lost = 0

    for k in range(4000):
        t += 0.004
        if rng.random() < 0.3:  # a forgery
            fq = q + rng.normal(0, rng.choice([1e-3, 0.05, 1.0]), 7)
            fs = int((seq + rng.choice([1, 2, 30, 2**31 - 1, 2**31, -5, rng.integers(0, 2**32)])) % 2**32)
            fb = Feedback(q=fq, seqno=fs, received=t)
            before, t_before = gate.last_q.copy(), gate.last_t
            if gate.check(fb) is None and f.accept(fs):
                gate.commit(fb)
                allowed = arm.velocity_limit * (t - t_before + s.period) + s.plausibility_margin
                assert (np.abs(fq - before) <= allowed + 1e-12).all()
            continue
        seq += 1
        q = q + rng.normal(0, 1e-4, 7)
        fb = Feedback(q=q.copy(), seqno=seq, received=t)
        if gate.check(fb) is None and f.accept(seq):
            gate.commit(fb)
            lost = 0
        else:
            lost += 1
        assert lost <= 8, f"genuine stream lost at packet {k}"


def test_session_filters_survive_seeded_hostile_streams():
    """Over UDP on 127.0.0.1: genuine feedback from the locked robot address, fuzzed
    packets and forged packets reusing the robot's sequence numbers from the same
    address. The session only ever returns finite, valid feedback; forgeries of a used
    seqno are counted as conflicts."""
    rng = np.random.default_rng(3)
    arm = es.load_robot("yumi_right")
    with EGMSession(0, host="127.0.0.1") as session:
        robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        robot.bind(("127.0.0.1", 0))
        target = ("127.0.0.1", session.port)
        hostile = _mutations(rng, 1200)
        got, seq = [], 0
        try:
            for k in range(400):
                seq += 1
                robot.sendto(encode_robot_message(seqno=seq, q=arm.q_home + 1e-4 * k, tm=4 * seq), target)
                for data in hostile[3 * k: 3 * k + 3]:
                    robot.sendto(data, target)
                if k % 10 == 5:  # a forgery of an already used seqno with other joints
                    robot.sendto(encode_robot_message(seqno=seq, q=arm.q_home + 0.01, tm=4 * seq), target)
                fb = session.receive(timeout=0.02)
                if fb is not None:
                    got.append(fb)
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                fb = session.receive(timeout=0.05)
                if fb is None:
                    break
                got.append(fb)
        finally:
            robot.close()
    assert len(got) > 300
    for fb in got:
        assert fb.q.shape == (7,) and np.isfinite(fb.q).all() and fb.mci_state == "running"
    assert session.conflicts >= 30
    assert sum(session.rejected.values()) >= 1200 * 0.5


def test_policy_loader_rejects_every_bit_flip(tmp_path):
    """Seeded single-bit flips anywhere in a policy file: each is a PolicyFileError (the
    header's checksums cover the tensors, strict parsing covers the header)."""
    path = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(2, (8, 8), (6, 6), seed=0), path)
    good = path.read_bytes()
    rng = np.random.default_rng(11)
    bad = tmp_path / "bad.safetensors"
    accepted = []
    for k in range(300):
        b = bytearray(good)
        i = int(rng.integers(0, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(b))
        try:
            es.load_policy(bad)
            accepted.append(i)
        except es.PolicyFileError:
            pass
    for n in (0, 7, 8, len(good) // 2, len(good) - 1):  # truncations
        bad.write_bytes(good[:n])
        with pytest.raises(es.PolicyFileError):
            es.load_policy(bad)
    assert accepted == []
