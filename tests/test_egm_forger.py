"""Hostile senders over UDP on 127.0.0.1, and the process hygiene of `es-impedance yumi
--loopback`.

A forger beside the loopback robot sends plausible-looking EgmRobot packets (from its own
port, and from the robot's own address with sequence numbers ahead of the robot's and the
joints dragged away): the streamed reference never exceeds the speed limit against its
previous value and the session either ignores the forger or stops safely. One packet
with seqno + 2**31 - 1 does not end the session. The yumi verb rejects bad --seconds,
ends the loopback robot on every exit path, and a loopback robot whose parent was killed
(SIGKILL) ends itself.

Network: 127.0.0.1 only, ephemeral ports, every loop bounded in time.
Why one module of this length: every test drives the same forger against the same loopback robot.
"""

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("abb_robot_client")

import es_impedance as es  # noqa: E402
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.egm.control import ImpedanceLoop  # noqa: E402
from es_impedance.egm.loopback import LoopbackRobot  # noqa: E402
from es_impedance.egm.safety import SafetyConfig  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.wire import encode_robot_message  # noqa: E402
from egm_fixtures import arm, short_gil_slices, stiff_policy  # noqa: E402,F401 (pytest fixtures)

ROOT = Path(__file__).resolve().parents[1]
SAFETY_STOPS = {"session_conflict", "implausible_feedback", "feedback_lost"}


def _loop(arm, session, **safety):
    p0, R0 = arm.forward_kinematics(arm.q_home)
    c = CartesianESController(arm, stiff_policy(), goal=(p0 + np.array([0.03, 0.04, -0.05]), R0))
    loop = ImpedanceLoop(c, session, safety=SafetyConfig(hold_after=0.05, start_timeout=3.0, **safety))
    sent = []
    real = session.send_reference

    def record(q, qd):
        sent.append(np.array(q))
        return real(q, qd)

    session.send_reference = record
    return loop, sent


def _forge(robot, session, stop, mode, sent):
    """Forger thread: 'port' sends from its own socket; 'robot' injects from the robot's
    address, seqno a few ahead, joints dragged away at a plausible speed."""
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    drag = 0.0
    try:
        while not stop.is_set():
            snap = robot.snapshot()
            q = snap["q"].copy()
            drag -= 0.8 * robot.robot.velocity_limit[0] * 0.004  # against the goal's own motion (+)
            q[0] += drag
            msg = encode_robot_message(seqno=robot.seqno + 3, q=q, tm=int(snap["t"] * 1000) + 12)
            if mode == "port":
                other.sendto(msg, ("127.0.0.1", session.port))
            else:
                robot.inject(msg)
            sent.append(msg)
            time.sleep(0.004)
    finally:
        other.close()


@pytest.mark.parametrize("mode", ["port", "robot"])
def test_a_forger_cannot_steer_the_arm(arm, mode):
    with EGMSession(0, host="127.0.0.1") as session:
        with LoopbackRobot(session.port, robot=arm, max_duration=30.0) as robot:
            loop, sent = _loop(arm, session)
            q_start = loop.start(q_expected=arm.q_home).q
            stop = threading.Event()
            forged = []
            forger = threading.Thread(target=_forge, args=(robot, session, stop, mode, forged), daemon=True)
            forger.start()
            try:
                res = loop.run(duration=2.0, handle_sigint=False)
            finally:
                stop.set()
                forger.join(2.0)
            time.sleep(0.05)
            snap = robot.snapshot()
    d = np.abs(np.diff(np.array([q_start] + sent), axis=0))
    assert np.all(d <= loop.safety.max_speed * loop.period + 1e-12)  # the reference never jumps
    assert len(forged) > (0 if not res.clean else 10)  # a safety stop may come after a few forgeries
    if mode == "port":  # ignored: locked onto the robot's address and port
        assert res.reason == "duration" and res.clean
        assert session.rejected["foreign_sender"] > 10
    else:  # from the robot's own address: rejected as implausible (ignored) or detected -> safe stop
        assert res.clean or res.reason in SAFETY_STOPS, res.reason
        assert session.conflicts + session.rejected["implausible_motion"] + session.rejected[
            "implausible_tracking"] > 0
    if mode == "port":  # the forger was ignored entirely: the arm reached the goal
        assert np.linalg.norm(snap["tool_position"] - loop.controller.goal_position) < 0.01
    # dragged at most a bounded amount: the goal moves joint 1 by about +0.27 rad, the
    # forger pulls it negative at 2.5 rad/s; the reference follows at <= max_speed only
    # while the forged joints stay within tracking_limit (+ margin) of it or for
    # implausible_window s after: (0.11 rad / (2.5 - 1.57) rad/s + 0.05 s) x 1.57 rad/s ~ 0.26 rad
    assert snap["q"][0] - q_start[0] > -0.26


def test_one_packet_with_seqno_plus_2_31_does_not_end_the_session(arm):
    """One packet with seqno + 2**31 - 1 from the robot's address made every
    genuine packet after it 'out of order' until feedback_lost."""
    with EGMSession(0, host="127.0.0.1") as session:
        with LoopbackRobot(session.port, robot=arm, max_duration=30.0) as robot:
            loop, _ = _loop(arm, session)
            loop.start(q_expected=arm.q_home)
            for _ in range(20):
                assert loop.step() is None
            robot.inject(robot.make_feedback(seqno=robot.seqno + (1 << 31) - 1))
            res = loop.run(duration=0.6, handle_sigint=False)
    assert res.reason == "duration" and res.clean
    assert session.accepted > 100 and session.rejected["out_of_order"] >= 1


# ------------------------------------------------------------------ volleys, two streams, forces
def test_a_volley_and_a_1e300_newton_reading_from_the_robots_address_end_in_a_safe_stop(arm):
    """Against our own EGM robot on 127.0.0.1: one packet with the exact joints
    and force z = 1e300 N, then a volley of 40 back-to-back packets from the robot's own
    address each moving joint 1 another 0.0225 rad (the old gate accepted them one by one:
    31 deg). The reading is rejected (hold, resume), the volley is implausible (rate and
    motion) and ends the run in a safety stop with a named reason; the streamed reference
    stays within 2 deg of its settled posture. A clean stop (exit 0) here is a failure."""
    p0, R0 = arm.forward_kinematics(arm.q_home)
    c = CartesianESController(arm, stiff_policy(), goal=(p0 + np.array([0.0, 0.02, -0.02]), R0))
    with EGMSession(0, host="127.0.0.1") as session:
        with LoopbackRobot(session.port, robot=arm, max_duration=30.0, force_sensor=True) as robot:
            loop = ImpedanceLoop(c, session, safety=SafetyConfig(hold_after=0.05, start_timeout=3.0))
            sent = []
            real = session.send_reference

            def record(q, qd):
                sent.append(np.array(q))
                return real(q, qd)

            session.send_reference = record
            loop.start(q_expected=arm.q_home)
            state = {"n": 0}

            def attack(lp):
                state["n"] += 1
                snap = robot.snapshot()
                if state["n"] == 250:  # settled (1 s)
                    state["settled"], state["k"] = sent[-1].copy(), len(sent)
                    robot.inject(encode_robot_message(seqno=robot.seqno + 3, q=snap["q"], tm=int(snap["t"] * 1000),
                                                      force=[0.0, 0.0, 1e300, 0.0, 0.0, 0.0]))
                elif state["n"] == 300:
                    q, seq = snap["q"].copy(), robot.seqno
                    for k in range(40):
                        q[0] += 0.0225
                        robot.inject(encode_robot_message(seqno=seq + 3 + k, q=q, tm=int(snap["t"] * 1000) + 4 * k))

            res = loop.run(duration=4.0, handle_sigint=False, on_cycle=attack)
    assert state["n"] >= 300, "the attack never ran"
    assert not res.clean and res.reason in ("implausible_feedback", "session_conflict"), res.reason
    rejected = {e["data"]["reason"] for e in res.events if e["kind"] == "packet_rejected"}
    assert "implausible_force" in rejected and rejected & {"implausible_rate", "implausible_motion"}
    assert [e for e in res.events if e["kind"] == "hold" and e["data"].get("reason") == "implausible_feedback"]
    after = np.array(sent[state["k"]:])
    assert np.degrees(np.abs(after - state["settled"]).max()) < 2.0
    assert np.abs(loop.virtual.wrench).max() < 1.0  # the reading never reached the admittance


def _session_with_gate(arm, **safety):
    from es_impedance.egm.plausibility import FeedbackGate

    gate = FeedbackGate(SafetyConfig(**safety).resolved(arm), arm.velocity_limit)
    return EGMSession(0, host="127.0.0.1", gate=gate), gate


def _drain(session, seconds=0.2):
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        fb = session.receive(timeout=0.02)
        if fb is not None:
            got.append(fb)
    return got


def test_a_second_stream_is_a_conflict_even_when_the_gate_rejects_it(arm):
    """The genuine packets failed the gate before the sequence check, so the
    conflict detector never saw two streams. Each decoded packet's joints are kept under
    its seqno, accepted or not: a forged packet 0.5 rad away with the robot's next seqno is
    rejected by the gate (implausible_motion) and the genuine one with the same seqno, arriving
    after it, is a conflict; the other way round as well. Fails when only accepted packets
    are remembered."""
    session, gate = _session_with_gate(arm)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    target = ("127.0.0.1", session.port)
    q = arm.q_home.copy()
    forged = q + np.r_[0.5, np.zeros(6)]
    try:
        with session:
            for seq in range(1, 6):
                robot.sendto(encode_robot_message(seqno=seq, q=q, tm=4 * seq), target)
                time.sleep(0.004)
            assert len(_drain(session, 0.05)) >= 1
            robot.sendto(encode_robot_message(seqno=6, q=forged, tm=24), target)  # forged first: the gate rejects it
            time.sleep(0.004)
            robot.sendto(encode_robot_message(seqno=6, q=q, tm=24), target)  # the genuine one: a conflict
            time.sleep(0.004)
            robot.sendto(encode_robot_message(seqno=7, q=q, tm=28), target)  # genuine first
            time.sleep(0.004)
            robot.sendto(encode_robot_message(seqno=7, q=forged, tm=28), target)  # then the forgery: a conflict
            _drain(session, 0.1)
    finally:
        robot.close()
    assert session.rejected["implausible_motion"] == 1
    assert session.rejected["sequence_conflict"] == 2 and session.conflicts == 2



def _send_stream(tx, session, arm, seqnos, q):
    for seq in seqnos:
        tx.sendto(encode_robot_message(seqno=seq, q=q, tm=4 * seq), ("127.0.0.1", session.port))
        time.sleep(0.004)


def test_a_sequence_number_reused_a_few_packets_later_with_other_joints_is_a_conflict(arm):
    """The session remembers the joints of its last 64 sequence numbers, not only the
    latest: after the robot's 1..10, a packet with seqno 5 and its joints is only out of
    order, one with seqno 6 and other joints (1 mrad: plausible) is a conflict. Fails when
    fewer packets are remembered (a second sender lagging a few numbers behind the robot
    would never be seen)."""
    session, gate = _session_with_gate(arm)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    q = arm.q_home.copy()
    try:
        with session:
            _send_stream(tx, session, arm, range(1, 11), q)
            assert len(_drain(session, 0.1)) >= 1
            _send_stream(tx, session, arm, [5], q)
            _send_stream(tx, session, arm, [6], q + np.r_[0.0, 0.0, 1e-3, np.zeros(4)])
            _drain(session, 0.1)
    finally:
        tx.close()
    assert session.rejected["out_of_order"] == 1, session.rejected
    assert session.rejected["sequence_conflict"] == 1 and session.conflicts == 1, session.rejected


def test_an_out_of_order_packet_never_enters_the_gates_history(arm):
    """The gate commits a packet only after the sequence filter accepted it: a late packet
    (seqno 4 after 5, 6, 7; plausible joints 2 mrad away) is rejected as out of order and
    leaves the gate's accepted history as the in-order stream left it (last joints and
    time, the streak that counts toward resume_packets). Fails when the gate commits
    before the sequence check (a replayed or late stream could then count toward a resume
    and reset the tracking timer)."""
    session, gate = _session_with_gate(arm)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    q = arm.q_home.copy()
    try:
        with session:
            _send_stream(tx, session, arm, [1, 2, 3, 5, 6, 7], q)
            assert len(_drain(session, 0.1)) >= 1
            streak, last_t, last_q = gate.streak, gate.last_t, gate.last_q.copy()
            assert streak == 6 and session.accepted == 6
            _send_stream(tx, session, arm, [4], q + np.r_[2e-3, np.zeros(6)])
            _drain(session, 0.1)
    finally:
        tx.close()
    assert session.rejected["out_of_order"] == 1 and sum(session.rejected.values()) == 1, session.rejected
    assert gate.streak == streak and gate.last_t == last_t and np.array_equal(gate.last_q, last_q)

def test_packets_read_together_keep_their_kernel_arrival_times(arm):
    """Plausibility is judged on the receive clock. Five packets sent 4 ms apart
    and read in one drain were all stamped with the time of the read (a backlog looked like a
    volley); now each keeps its kernel arrival time on the session clock."""
    if not sys.platform.startswith("linux"):
        pytest.skip("kernel arrival stamps (SO_TIMESTAMPNS) are Linux")
    stamps = []
    with EGMSession(0, host="127.0.0.1") as session:
        real = session._read_one

        def spy():
            got, fb = real()
            if fb is not None:
                stamps.append(fb.received)
            return got, fb

        session._read_one = spy
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for seq in range(1, 6):
                tx.sendto(encode_robot_message(seqno=seq, q=arm.q_home, tm=4 * seq), ("127.0.0.1", session.port))
                time.sleep(0.004)
            t_read = time.monotonic()
            assert session.receive(timeout=0.5) is not None
        finally:
            tx.close()
    assert len(stamps) == 5 and session.last_drained == 5
    gaps = np.diff(stamps)
    assert np.all(gaps > 0.003) and stamps[-1] <= t_read + 1e-3


def test_a_non_finite_force_reading_counts_as_implausible(arm):
    """A NaN in measuredForce is refused by the decoder; the session reports it as an
    implausible reading (counted toward hold and stop), not merely malformed."""
    pb_force = [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]
    from es_impedance.egm.wire import protobuf_module

    m = protobuf_module().EgmRobot()
    m.ParseFromString(encode_robot_message(seqno=1, q=arm.q_home, tm=4, force=[0.0] * 6))
    m.measuredForce.ClearField("force")
    m.measuredForce.force.extend(pb_force)
    session, gate = _session_with_gate(arm)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with session:
            tx.sendto(m.SerializeToString(), ("127.0.0.1", session.port))
            _drain(session, 0.05)
    finally:
        tx.close()
    assert session.rejected["implausible_force"] == 1 and gate.implausible == 1


# ------------------------------------------------------------------ process hygiene
def _loopback_children(pid):
    """pids of live `es_impedance.egm.loopback` processes whose parent is ``pid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z" and b"es_impedance.egm.loopback" in cmd:
            out.append(int(entry))
    return out


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _policy_file(tmp_path):
    path = tmp_path / "p.safetensors"
    es.save_policy(stiff_policy(), path)
    return path


@pytest.mark.parametrize("seconds", ["nan", "inf", "-5", "0"])
def test_yumi_verb_rejects_bad_seconds(tmp_path, capsys, seconds):
    """--seconds nan once ran forever, -5 said 'start refused (no_feedback)'."""
    from es_impedance import cli

    code = cli.main(["yumi", "--policy", str(_policy_file(tmp_path)), "--loopback", "--robot-port", "0",
                     "--seconds", seconds])
    err = capsys.readouterr().err
    assert code == 2 and "--seconds: expected a finite run time > 0" in err


def test_yumi_verb_needs_robot_ip_for_a_real_robot(tmp_path, capsys):
    from es_impedance import cli

    code = cli.main(["yumi", "--policy", str(_policy_file(tmp_path)), "--robot-port", "0"])
    assert code == 2 and "--robot-ip: required" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_every_exit_path_of_the_loopback_verb_ends_the_robot_process(tmp_path, capsys):
    """An invalid safety argument (exit 2) starts no robot; a refused start (exit 4: wrong
    wire layout, every packet malformed) ends the one it started."""
    from es_impedance import cli

    ckpt = _policy_file(tmp_path)
    common = ["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--certify-budget", "quick",
              "--force"]
    code = cli.main(common + ["--tracking-limit-deg", "-1"])
    assert code == 2 and "tracking_limit" in capsys.readouterr().err
    assert _loopback_children(os.getpid()) == []
    code = cli.main(common + ["--layout", "yumi_joints7", "--seconds", "2"])
    assert code == 4, capsys.readouterr().err
    assert _loopback_children(os.getpid()) == []


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killing_the_controller_ends_the_loopback_robot(tmp_path):
    """SIGKILL on `run_egm.py --loopback` (no cleanup code can run): the robot process
    notices its parent is gone and ends itself, instead of running for --seconds + 5."""
    cmd = [sys.executable, str(ROOT / "examples" / "yumi" / "run_egm.py"), "--policy", str(_policy_file(tmp_path)),
           "--robot-port", "0", "--loopback", "--seconds", "120", "--certify-budget", "quick", "--force"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    children = []
    try:
        t0 = time.monotonic()
        lines = []
        while time.monotonic() - t0 < 90:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("streaming"):
                break
        assert any(line.startswith("streaming") for line in lines), "".join(lines)
        children = _loopback_children(proc.pid)
        assert len(children) == 1
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and _alive(children[0]):
            time.sleep(0.1)
        assert not _alive(children[0]), "the loopback robot outlived its controller"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for pid in children:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
