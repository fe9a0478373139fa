"""End to end over UDP on 127.0.0.1: the controller (EGMSession + ImpedanceLoop in
admittance mode) against the loopback EGM robot (MuJoCo + ABB-like inner loop).

Reaching a goal with lag and packet loss; a rigid table (unsensed contact: the tracking
clamp bounds the reference, without it the reference runs through the table) and a
compliant surface with a force sensor (the virtual model yields); loss of feedback ->
hold -> stop within the configured times; malformed, out-of-order and foreign packets;
start refusals (no feedback, stale, far from the model, motors off, near a limit, moving); the
robot leaving EGM; request_stop; Ctrl-C on the example script; the certificate gate of
`es-impedance yumi`.

Network: 127.0.0.1 only, ephemeral ports (bind 0), every loop bounded in time. Timing
assertions are functional (watchdog) and generous: the suite runs on a busy machine.
"""

import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("abb_robot_client")

import es_impedance as es  # noqa: E402
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.egm.admittance import VirtualModelConfig  # noqa: E402
from es_impedance.egm.control import ImpedanceLoop  # noqa: E402
from es_impedance.egm.errors import StartRefused  # noqa: E402
from es_impedance.egm.loopback import LoopbackRobot  # noqa: E402
from es_impedance.egm.safety import SafetyConfig  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.simulated_arm import table  # noqa: E402
from es_impedance.egm.wire import YUMI_JOINTS7_LAYOUT, encode_robot_message  # noqa: E402
from egm_fixtures import arm, short_gil_slices, stiff_policy  # noqa: E402,F401 (pytest fixtures)

ROOT = Path(__file__).resolve().parents[1]
TOLERANT = dict(hold_after=0.05, start_timeout=3.0)  # tests not about the watchdog


@pytest.fixture(scope="module")
def policy():
    pi = stiff_policy()
    return pi


def make_controller(arm, policy, offset):
    p0, R0 = arm.forward_kinematics(arm.q_home)
    c = CartesianESController(arm, policy, goal=(p0 + np.asarray(offset), R0))
    c.torque(arm.q_home, np.zeros(7))  # compile / load the kernel outside the timed loop
    return c


@contextmanager
def rig(arm, policy, offset=(0.03, 0.04, -0.05), safety=None, virtual=None, **robot_options):
    with EGMSession(0, host="127.0.0.1") as session:
        robot = LoopbackRobot(session.port, robot=arm, max_duration=30.0, **robot_options)
        try:
            robot.start()
            loop = ImpedanceLoop(make_controller(arm, policy, offset), session,
                                 safety=safety or SafetyConfig(**TOLERANT), virtual=virtual)
            yield loop, robot, session
        finally:
            robot.stop()


def drive(loop, seconds):
    """Run loop.step() for ``seconds``; record (t, |q_ref - q_meas|_inf) per cycle."""
    rec = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        reason = loop.step()
        assert reason is None, reason
        if loop.last_command is not None and loop.last_feedback is not None:
            fb = loop.last_feedback
            rec.append((time.monotonic() - t0, float(np.abs(loop.last_command[0] - fb.q).max()),
                        np.nan if fb.force is None else fb.force[2]))
    return np.array(rec)


# ------------------------------------------------------------------ reaching
def test_reaches_goal_through_the_loopback_robot_with_lag_and_loss(arm, policy):
    with rig(arm, policy, lag=0.008, feedback_loss=0.02, command_loss=0.02, seed=1) as (loop, robot, session):
        loop.start(q_expected=arm.q_home)
        res = loop.run(duration=3.0, handle_sigint=False)
        assert res.reason == "duration" and res.clean
        time.sleep(0.1)
        snap = robot.snapshot()
        goal = loop.controller.goal_position
        assert np.linalg.norm(snap["tool_position"] - goal) < 3e-3
        assert snap["rejected"] == {} and snap["dropped_feedback"] > 0 and snap["dropped_commands"] > 0
        seq = robot.history()["command_seqnos"]
        assert seq.size > 300 and np.all(np.diff(seq) > 0)  # increasing sequence numbers
        assert np.abs(snap["qd_ref"]).max() < 1e-9  # clean stop braked the reference to rest
        assert res.stats["cycles"] > 300 and res.stats["median"] > 0
        if sys.platform.startswith("linux"):  # kernel arrival stamps -> answer: one per cycle
            lat, comp = np.array(loop.stats.latency), np.array(loop.stats.compute)
            # a packet read while draining may have arrived after the wait ended: only the
            # typical cycle is bounded by its compute time
            assert lat.size == comp.size and np.all((lat > 0) & (lat < 1.0))
            assert np.median(lat) >= np.median(comp)


# ------------------------------------------------------------------ contact
@pytest.mark.parametrize("clamp", [0.05, None])
def test_unsensed_rigid_contact_the_clamp_bounds_the_reference(arm, policy, clamp):
    """Goal 6 cm below a rigid table top, no force sensor: the robot stops on the table.
    With the tracking clamp the reference stays within 0.05 rad of the measured joints,
    except while the clamp is short of it within the acceleration bound (issue 22: no
    reply exceeds it, the clamp included): then the loop holds until they agree, and the
    shortfall stays below the plausibility margin. Without the clamp the virtual model
    goes on to the goal and the reference leaves the robot."""
    safety = SafetyConfig(tracking_limit=clamp, **TOLERANT)
    with rig(arm, policy, offset=(0.0, 0.0, -0.08), safety=safety, lag=0.008, obstacles=(table(0.14),)) as (
        loop, robot, _
    ):
        loop.start(q_expected=arm.q_home)
        rec = drive(loop, 2.0)
        assert robot.history()["contact"].any()
        p_robot = robot.snapshot()["tool_position"]
        assert p_robot[2] > 0.22  # the table holds the arm: gripper bottom near z = 0.14
        if clamp is not None:
            assert rec[:, 1].max() <= clamp + loop.safety.plausibility_margin
            short = [e for e in loop.log.of_kind("hold") if e.data.get("reason") == "tracking_deficit"]
            assert rec[:, 1].max() <= clamp + 1e-9 or short  # beyond the clamp only while holding for it
            assert "tracking_limit" in loop.log.kinds()
        else:
            assert rec[:, 1].max() > 0.1
            p_virtual, _ = arm.forward_kinematics(loop.virtual.q)
            assert p_virtual[2] < p_robot[2] - 0.03  # the reference went through the table


def test_sensed_compliant_contact_virtual_model_yields(arm, policy):
    """A spring-like surface and a wrist force sensor (measuredForce): the measured wrench
    pushes the virtual model back; it settles on the surface with a steady force that
    balances the policy, the reference stays close to the robot, the clamp never acts."""
    virtual = VirtualModelConfig(damping=10.0, added_inertia=0.5)
    with rig(arm, policy, offset=(0.0, 0.0, -0.08), virtual=virtual, lag=0.008, force_sensor=True,
             obstacles=(table(0.14, stiffness=2000.0),)) as (loop, robot, _):
        loop.start(q_expected=arm.q_home)
        rec = drive(loop, 3.0)
        late = rec[rec[:, 0] > 2.5]
        assert 1.0 < np.nanmean(late[:, 2]) < 10.0 and np.nanstd(late[:, 2]) < 0.5
        assert rec[:, 1].max() < 0.01
        assert "tracking_limit" not in loop.log.kinds()
        terms = loop.controller.terms(loop.virtual.q, loop.virtual.v)
        assert abs(terms.u[2] + np.nanmean(late[:, 2])) < 1.5  # force balance (N)
        p_virtual, _ = arm.forward_kinematics(loop.virtual.q)
        assert p_virtual[2] > loop.controller.goal_position[2] + 0.04


# ------------------------------------------------------------------ watchdog
def test_loss_of_feedback_holds_then_stops_within_configured_times(arm, policy):
    hold_after, stop_after = 0.008, 0.6
    safety = SafetyConfig(hold_after=hold_after, stop_after=stop_after, start_timeout=3.0)
    with rig(arm, policy, safety=safety) as (loop, robot, _):
        loop.start(q_expected=arm.q_home)
        drive_until = time.monotonic() + 0.4
        while time.monotonic() < drive_until:
            assert loop.step() is None
        n_hold = len(loop.log.of_kind("hold"))
        robot.pause_feedback()
        t_pause = time.monotonic()
        res = loop.run(duration=5.0, handle_sigint=False)
        assert res.reason == "feedback_lost" and not res.clean
        holds = loop.log.of_kind("hold")[n_hold:]
        stops = [e for e in loop.log.of_kind("stop") if e.data.get("late") is not None]
        assert holds and stops
        last_fb = loop.watchdog.last_feedback  # packets queued before the pause may be read a little later
        assert last_fb - t_pause < 0.5
        slack = 0.5  # scheduling on a busy shared machine; functionally: hold first, stop after stop_after
        assert hold_after <= holds[0].data["late"] < hold_after + slack
        assert holds[0].t - last_fb < hold_after + slack
        assert stop_after <= stops[-1].data["late"] < stop_after + slack
        assert holds[0].t < stops[-1].t
        # during the hold the robot received a braking, then constant, zero-speed reference:
        # the last commands before streaming stopped (stop_after >> braking time) are at rest
        h = robot.history()
        last = np.argsort(h["command_t"])[-5:]
        assert len(last) == 5
        assert np.abs(h["qd_ref"][last]).max() < 1e-9
        assert np.ptp(h["q_ref"][last], axis=0).max() < 1e-9


def test_short_feedback_gap_holds_and_resumes(arm, policy):
    safety = SafetyConfig(hold_after=0.008, stop_after=1.0, start_timeout=3.0)
    with rig(arm, policy, safety=safety) as (loop, robot, _):
        loop.start(q_expected=arm.q_home)
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            assert loop.step() is None
        n0 = len(loop.log)
        robot.pause_feedback(0.15)
        deadline = time.monotonic() + 0.8
        while time.monotonic() < deadline:
            assert loop.step() is None
        kinds = loop.log.kinds()[n0:]
        assert "hold" in kinds and "resume" in kinds[kinds.index("hold"):]
        assert "stop" not in kinds


# ------------------------------------------------------------------ bad packets
def test_malformed_out_of_order_and_foreign_packets_are_rejected(arm, policy):
    import socket

    with rig(arm, policy) as (loop, robot, session):
        loop.start(q_expected=arm.q_home)
        for _ in range(25):
            assert loop.step() is None
        seq = robot.seqno
        robot.inject(b"\x00\x01garbage\xff")  # undecodable
        robot.inject(encode_robot_message(seqno=seq + 1, q=np.zeros(7))[:7])  # truncated
        robot.inject(robot.make_feedback(seqno=max(seq - 20, 0)))  # out of order
        robot.inject(robot.make_feedback(seqno=seq))  # repeated
        bad = encode_robot_message(seqno=seq + 500, q=np.zeros(7), layout=YUMI_JOINTS7_LAYOUT)
        robot.inject(bad)  # wrong joint layout (7 + 0 values)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.1", 0))
        other.sendto(encode_robot_message(seqno=seq + 1000, q=np.zeros(7)), ("127.0.0.1", session.port))
        other.close()
        res = loop.run(duration=0.5, handle_sigint=False)
        assert res.reason == "duration" and res.clean
        rej = session.rejected
        assert rej["undecodable"] + rej["malformed"] >= 3
        # an old seqno re-sent with the robot's current (other) joints is a conflict, not a repeat
        assert rej["out_of_order"] + rej["sequence_conflict"] >= 2 and rej["foreign_sender"] >= 1
        assert len(loop.log.of_kind("packet_rejected")) >= 6
        # none of them moved the reference: the arm is still near the true state
        snap = robot.snapshot()
        assert np.abs(loop.last_feedback.q - snap["q"]).max() < 0.05


def test_a_flood_of_bad_packets_is_counted_not_logged_one_by_one(arm, policy):
    with rig(arm, policy) as (loop, robot, session):
        loop.start(q_expected=arm.q_home)
        for _ in range(10):
            assert loop.step() is None
        for k in range(3000):
            robot.inject(b"\xff\xfe" + k.to_bytes(4, "little"))
            if k % 100 == 0:
                assert loop.step() is None
        res = loop.run(duration=0.3, handle_sigint=False)
        assert res.reason == "duration"
        assert session.rejected["undecodable"] + session.rejected["malformed"] >= 100
        assert len(loop.log.of_kind("packet_rejected")) <= 2 * 20 + 6


# ------------------------------------------------------------------ start refusals
@pytest.mark.parametrize(
    "options, reason",
    [
        (dict(q0="far"), "far_from_model"),
        (dict(period=0.05), "stale_feedback"),
        (dict(paused=True), "no_feedback"),
        (dict(motors_off=True), "motors_off"),
        (dict(state=dict(rapid_running=False)), "rapid_stopped"),
        (dict(state=dict(mci_state="stopped")), "egm_not_running"),
        (dict(q0="limit"), "near_joint_limit"),
        (dict(moving=True), "robot_moving"),
    ],
)
def test_start_is_refused(arm, policy, options, reason):
    robot_opts = {}
    if options.get("q0") == "far":
        q0 = arm.q_home.copy()
        q0[0] += 0.2
        robot_opts["q0"] = q0
    elif options.get("q0") == "limit":
        q0 = arm.q_home.copy()
        q0[4] = arm.upper[4] - 0.01
        robot_opts["q0"] = q0
    if "period" in options:
        robot_opts["period"] = options["period"]
    if options.get("paused"):
        robot_opts["paused"] = True
    safety = SafetyConfig(start_timeout=0.6)
    with rig(arm, policy, safety=safety, **robot_opts) as (loop, robot, _):
        if options.get("motors_off"):
            robot.set_state(motors_on=False)
        if "state" in options:  # the robot is not running from the first packet on
            robot.set_state(**options["state"])
        if options.get("moving"):
            target = arm.q_home.copy()
            target[0] += 1.0
            robot.move_to(target)
            time.sleep(0.1)
        with pytest.raises(StartRefused) as info:
            loop.start(q_expected=arm.q_home)
        assert info.value.reason == reason
        assert loop.log.of_kind("start_refused")[-1].data["reason"] == reason
        assert not loop.started and robot.snapshot()["accepted"] == 0  # nothing was streamed


def test_robot_leaving_egm_stops_the_controller(arm, policy):
    with rig(arm, policy, comm_timeout=0.2) as (loop, robot, _):
        loop.start(q_expected=arm.q_home)
        for _ in range(25):
            assert loop.step() is None
        robot.set_state(mci_state="stopped")
        res = loop.run(duration=2.0, handle_sigint=False)
        assert res.reason == "robot_stopped" and not res.clean
        assert "robot_state" in loop.log.kinds()


def test_request_stop_from_another_thread_stops_cleanly(arm, policy):
    import threading

    with rig(arm, policy) as (loop, robot, _):
        loop.start(q_expected=arm.q_home)
        timer = threading.Timer(0.4, loop.request_stop)
        timer.start()
        res = loop.run(duration=5.0, handle_sigint=False)
        timer.join()
        assert res.reason == "requested" and res.clean and res.duration < 3.0
        assert np.abs(loop.last_command[1]).max() < 1e-9


# ------------------------------------------------------------------ the example script
def _write_policy(path, pending=False):
    if pending:  # biased ICNN, never re-centred: certify fails (minimum_at_goal)
        pi = es.ESPolicy(3, (8, 8), (6, 6), icnn_bias=True, seed=1, recenter="manual")
        theta = pi.get_params()
        for r in pi.parameter_table():
            if r["name"].startswith("potential.b"):
                theta[r["start"]:r["stop"]] = 0.5
        pi.set_params(theta)
    else:
        pi = stiff_policy()
    es.save_policy(pi, path)
    return path


def test_ctrl_c_stops_the_example_cleanly(tmp_path):
    ckpt = _write_policy(tmp_path / "policy.safetensors")
    events = tmp_path / "events.json"
    cmd = [sys.executable, str(ROOT / "examples" / "yumi" / "run_egm.py"), "--policy", str(ckpt), "--arm", "right",
           "--robot-port", "0", "--loopback", "--seconds", "60", "--certify-budget", "quick",
           "--hold-after-ms", "50", "--events-json", str(events)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        t0 = time.monotonic()
        lines = []
        while time.monotonic() - t0 < 60:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("streaming"):
                break
        assert any(line.startswith("streaming") for line in lines), "".join(lines)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    text = "".join(lines) + out
    assert proc.returncode == 0, text
    assert "stopped: interrupt" in text
    import json

    log = json.loads(events.read_text())
    kinds = [e["kind"] for e in log["events"]]
    assert log["reason"] == "interrupt" and "interrupt" in kinds and kinds[-1] == "stop"


def test_cli_verb_refuses_an_uncertified_policy(tmp_path, capsys):
    """`es-impedance yumi` runs `python -m verify` first: a policy whose biased potential
    was never re-centred fails it, and nothing starts (no session, no robot)."""
    from es_impedance import cli

    ckpt = _write_policy(tmp_path / "pending.safetensors", pending=True)
    code = cli.main(["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--certify-budget", "quick"])
    err = capsys.readouterr().err
    assert code == 3 and "not certified" in err and "FAILED" in err


def test_pause_and_resume_feedback_flags():
    """pause_feedback() stops feedback until resume_feedback() (no network needed)."""
    robot = LoopbackRobot(9, max_duration=1.0)  # never started: no packets are sent
    try:
        robot.pause_feedback()
        assert robot._paused_until == float("inf")
        robot.resume_feedback()
        assert robot._paused_until == float("-inf")
        robot.pause_feedback(0.5)
        assert robot.elapsed() < robot._paused_until < robot.elapsed() + 0.6
    finally:
        close = getattr(robot, "close", None) or getattr(robot, "stop", None)
        if close:
            close()


def test_cli_refuses_realtime_priority_with_busy_wait_under_rt_throttling(tmp_path, capsys):
    """A SCHED_FIFO task that never sleeps is throttled 50 ms of every second by Linux's
    default RT budget: the verb refuses the combination (exit 2) before anything starts."""
    from es_impedance import cli
    from es_impedance.egm.app import rt_throttling

    budget = rt_throttling()
    if budget is None or budget < 0:
        pytest.skip("no RT throttling on this machine")
    ckpt = _write_policy(tmp_path / "p.safetensors")
    code = cli.main(["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--busy-wait",
                     "--realtime", "80"])
    err = capsys.readouterr().err
    assert code == 2 and "--realtime with --busy-wait" in err and "ms of every second" in err


def test_rt_throttling_reads_the_kernel_setting(tmp_path):
    from es_impedance.egm.app import rt_throttling

    f = tmp_path / "rt"
    f.write_text("950000\n")
    assert rt_throttling(str(f)) == 950000
    f.write_text("-1\n")
    assert rt_throttling(str(f)) == -1
    assert rt_throttling(str(tmp_path / "missing")) is None
