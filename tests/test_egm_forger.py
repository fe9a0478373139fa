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
from es_impedance.cartesian import CartesianESController  # noqa: E402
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
    """Issue 2: one packet with seqno + 2**31 - 1 from the robot's address made every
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
    """Issue 4: --seconds nan ran forever, -5 said 'start refused (no_feedback)'."""
    from es_impedance import cli

    code = cli.main(["yumi", "--policy", str(_policy_file(tmp_path)), "--loopback", "--robot-port", "0",
                     "--seconds", seconds])
    err = capsys.readouterr().err
    assert code == 2 and "--seconds: expected a finite run time > 0" in err


def test_yumi_verb_needs_robot_ip_for_a_real_robot(tmp_path, capsys):
    from es_impedance import cli

    code = cli.main(["yumi", "--policy", str(_policy_file(tmp_path)), "--robot-port", "0"])
    assert code == 2 and "--robot-ip: required" in capsys.readouterr().err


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
