"""Seeded, bounded fuzzing in CI (seconds): the EGM decoder, the session's filters (over
UDP on 127.0.0.1) and the policy-file loader. Each input either decodes / loads to
something valid or raises the module's own error, never anything else. The feedback gate
(issue 22) under seeded volleys, interleaved second streams and force-field mutations, on
its own and behind a session over UDP: nothing it accepts is more than the real arm or
sensor could have done."""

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


# ------------------------------------------------------------------ issue 22: volleys, two streams, force fields
def _flip_force(rng, force):
    """A force vector with one IEEE double mutated: a bit flip, a byte replaced, or a
    value replaced by NaN / inf / a subnormal / a huge number."""
    f = np.array(force, dtype=np.float64)
    i = int(rng.integers(0, 6))
    kind = int(rng.integers(0, 3))
    if kind == 0:
        b = bytearray(f[i:i + 1].tobytes())
        b[int(rng.integers(0, 8))] ^= 1 << int(rng.integers(0, 8))
        f[i] = np.frombuffer(bytes(b), dtype=np.float64)[0]
    elif kind == 1:
        b = bytearray(f[i:i + 1].tobytes())
        b[int(rng.integers(0, 8))] = int(rng.integers(0, 256))
        f[i] = np.frombuffer(bytes(b), dtype=np.float64)[0]
    else:
        f[i] = float(rng.choice([np.nan, np.inf, -np.inf, 5e-324, 3e231, -2.7e303, 1e30]))
    return f


def test_gate_holds_under_seeded_volleys_interleaved_streams_and_force_mutations():
    """A genuine trajectory (joints within 0.6 of the speed limits, a smooth contact force)
    with seeded attacks mixed in: volleys of 5..40 packets within 0.5 ms each moving a joint
    just inside the old per-packet allowance; stretches of a second stream 0.05..0.5 rad away
    alternating with the robot's; force fields mutated (bit flips, bytes, NaN, inf,
    subnormals, huge values). Every accepted packet stays within what the real arm can do
    since the last genuine one, every accepted force within the rated range and rate, every
    second stream makes conflicts, and the genuine stream is never lost for long."""
    from es_impedance.egm.plausibility import FeedbackGate

    arm = es.load_robot("yumi_right")
    s = SafetyConfig().resolved(arm)
    v, T, m = arm.velocity_limit, s.period, s.plausibility_margin
    rng = np.random.default_rng(2022)
    gate = FeedbackGate(s, v)
    gate.check_force = True
    freq, phase, amp = rng.uniform(0.2, 1.0, 7), rng.uniform(0, 6.3, 7), rng.uniform(0.05, 0.3, 7)
    amp = np.minimum(amp, 0.6 * v / (2 * np.pi * freq))

    def truth(t):
        return arm.q_home + amp * np.sin(2 * np.pi * freq * t + phase), \
            np.array([0.0, 0.0, 20.0 + 15.0 * np.sin(3.0 * t), 0.0, 0.5 * np.sin(2.0 * t), 0.0])

    def offer(q, t, f):
        packet = Feedback(q=q, received=t, force=f)
        why = gate.check(packet)
        if why is None:
            gate.commit(packet)
        else:
            gate.reject(why[0], t)
        return why is None

    t = 0.0
    q0, f0 = truth(t)
    offer(q0, t, f0)
    t_genuine, lost, streams, f_prev, t_f_prev = t, 0, 0, f0, t
    stretch_end, t_attack = -1.0, -1.0
    forged_offset = None
    for k in range(1, 12000):
        t = k * T + rng.uniform(0, 2e-4)
        q, f = truth(t)
        mutated = rng.random() < 0.05
        if mutated:
            f = _flip_force(rng, f)
        ok = offer(q, t, f)
        if ok:
            # the accepted force: the true one, or a mutation within the rated range and rate
            assert np.all(np.abs(f) <= gate.force_limit)
            assert np.all(np.abs(f - f_prev) <= gate.force_rate * (t - t_f_prev + T) + 1e-9)
            f_prev, t_f_prev = f, t
            if not mutated or np.allclose(f, truth(t)[1]):
                t_genuine, lost = t, 0
        elif not mutated and t - t_attack > 10 * T:  # during an attack the budget is shared with it
            lost += 1
            assert lost <= 2, f"genuine stream lost at packet {k}"
        r = rng.random()
        if forged_offset is not None:
            t_attack = t
        if r < 0.01:  # a volley
            t_attack = t
            i, qv = int(rng.integers(0, 7)), q.copy()
            for j in range(int(rng.integers(5, 41))):
                qv = qv.copy()
                qv[i] += rng.choice([-1, 1]) * 0.95 * (v[i] * T + m)
                tv = t + 1e-5 * (j + 1)
                if offer(qv, tv, f):
                    assert np.all(np.abs(qv - truth(tv)[0]) <= v * (tv - t_genuine + T) + m + 1e-9)
        elif r < 0.015 and t > stretch_end:  # a second stream for 30 periods
            forged_offset = np.zeros(7)
            forged_offset[int(rng.integers(0, 7))] = rng.choice([-1, 1]) * rng.uniform(0.05, 0.5)
            stretch_end, c0 = t + 30 * T, gate.conflicts
            streams += 1
        if forged_offset is not None:
            tf = t + T / 2
            qf = truth(tf)[0] + forged_offset
            if offer(qf, tf, truth(tf)[1]):
                assert np.all(np.abs(qf - truth(tf)[0]) <= v * (tf - t_genuine + T) + m + 1e-9)
            if t > stretch_end:
                assert gate.conflicts > c0, "a second stream went unnoticed"
                forged_offset = None
    assert streams >= 20 and gate.implausible > 200


def test_session_with_gate_survives_seeded_volleys_streams_and_force_mutations():
    """Over UDP on 127.0.0.1, from the robot's own address: a genuine stream every 4 ms
    (joints moving slowly, a small force), mutated force fields of genuine packets, volleys,
    and a second stream with its own increasing sequence numbers 0.3 rad away. Until the
    conflicts reach max_conflicts (where the control loop stops), the session only ever
    returns packets near the genuine joints with a force within the rated range; the
    volleys and the second stream are counted (rejections, conflicts)."""
    from es_impedance.egm.plausibility import FeedbackGate

    arm = es.load_robot("yumi_right")
    rng = np.random.default_rng(222)
    gate = FeedbackGate(SafetyConfig().resolved(arm), arm.velocity_limit)
    gate.check_force = True
    got, truth = [], {}
    with EGMSession(0, host="127.0.0.1", gate=gate) as session:
        robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        robot.bind(("127.0.0.1", 0))
        target = ("127.0.0.1", session.port)
        try:
            seq, forged_seq = 0, 10_000
            for k in range(300):
                seq += 1
                q = arm.q_home + 1e-4 * k
                force = np.array([0.0, 0.0, 5.0 + 0.01 * k, 0.0, 0.0, 0.0])
                truth[seq] = q
                msg = encode_robot_message(seqno=seq, q=q, tm=4 * seq, force=force)
                if k % 7 == 3:  # the same packet, its force field mutated (NaN and inf included)
                    m = protobuf_module().EgmRobot()
                    m.ParseFromString(msg)
                    m.measuredForce.ClearField("force")
                    m.measuredForce.force.extend(_flip_force(rng, force).tolist())
                    msg = m.SerializeToString()
                robot.sendto(msg, target)
                if k % 50 == 20:  # a volley (numbered apart: a volley in the robot's numbering is a conflict at once)
                    qv = q.copy()
                    for j in range(int(rng.integers(10, 41))):
                        qv = qv.copy()
                        qv[int(rng.integers(0, 7))] += 0.0225
                        robot.sendto(encode_robot_message(seqno=seq + 5000 + j, q=qv, tm=4 * seq, force=force), target)
                if k >= 240:  # a second stream, its own numbering
                    forged_seq += 1
                    robot.sendto(encode_robot_message(seqno=forged_seq, q=q + np.r_[0.3, np.zeros(6)],
                                                      tm=4 * seq, force=force), target)
                time.sleep(0.004)
                fb = session.receive(timeout=0.0)
                if fb is not None and session.conflicts + gate.conflicts < SafetyConfig().max_conflicts:
                    got.append(fb)  # what a loop would still use
        finally:
            robot.close()
    assert len(got) > 150
    reach = arm.velocity_limit * 2 * SafetyConfig().period + SafetyConfig().plausibility_margin
    for fb in got:  # near the genuine joints (drifting by 0.03): what the arm can do within two periods
        assert np.all(np.abs(fb.q - arm.q_home) <= 0.03 + reach)
        assert fb.force is not None and np.all(np.abs(fb.force) <= gate.force_limit)
    rej = session.rejected
    assert rej["implausible_force"] >= 10 and rej["implausible_rate"] + rej["implausible_motion"] >= 50
    assert session.conflicts + gate.conflicts >= 3
