"""Goal trajectories (es_impedance.egm.trajectory) and `es-impedance yumi --trajectory`: the CSV
format and its errors, and a short trajectory followed through the energy tank by the
admittance loop against the loopback EGM robot (UDP on 127.0.0.1)."""

import re
import sys
import time

import numpy as np
import pytest

import es_impedance as es
from es_impedance import cli
from es_impedance.control.controller import CartesianESController
from es_impedance.exceptions import InvalidInputError
from es_impedance.egm.trajectory import GoalTrajectory


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


def test_csv_round_trip_and_interpolation(tmp_path):
    tr = GoalTrajectory([0.0, 1.0, 3.0], [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.2, 0.0]])
    f = tmp_path / "g.csv"
    tr.to_csv(f)
    back = GoalTrajectory.from_csv(f)
    assert np.array_equal(back.times, tr.times) and np.array_equal(back.positions, tr.positions)
    assert np.allclose(tr.position(0.5), [0.05, 0.0, 0.0]) and np.allclose(tr.position(2.0), [0.1, 0.1, 0.0])
    assert np.allclose(tr.position(-1.0), [0, 0, 0]) and np.allclose(tr.position(9.0), [0.1, 0.2, 0.0])
    assert tr.duration == 3.0 and tr.max_speed == pytest.approx(0.1)
    # header in another order; no header at all
    (tmp_path / "h.csv").write_text("x,t,z,y\n0.1,0,0.3,0.2\n0.2,1,0.3,0.2\n")
    assert np.allclose(GoalTrajectory.from_csv(tmp_path / "h.csv").position(1.0), [0.2, 0.2, 0.3])
    (tmp_path / "n.csv").write_text("0,0.1,0.2,0.3\n")
    assert np.allclose(GoalTrajectory.from_csv(tmp_path / "n.csv").positions, [[0.1, 0.2, 0.3]])


@pytest.mark.parametrize("text, match", [
    ("", "no rows"), ("t,x,y,z\n", "no data rows"), ("t,x,y,z\n0,1,2\n", "line 2"),
    ("t,x,y,z\n0,a,0,0\n", "line 2"), ("t,x,y,z\n0,0,0,0\n0,1,1,1\n", "increase strictly"),
    ("t,x,y,z\n0,0,0,nan\n", "not finite"),
])
def test_bad_csv_is_named(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InvalidInputError, match=match):
        GoalTrajectory.from_csv(f)
    with pytest.raises(InvalidInputError, match="cannot read"):
        GoalTrajectory.from_csv(tmp_path / "missing.csv")


def test_cli_refuses_a_bad_trajectory_before_starting(tmp_path, capsys):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, seed=0), ckpt)
    f = tmp_path / "far.csv"
    f.write_text("t,x,y,z\n0,0.38,-0.2,0.25\n1,3.0,0.0,0.0\n")
    code = cli.main(["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--trajectory", str(f)])
    err = capsys.readouterr().err
    assert code == 2 and "point 1" in err and "reach" in err
    code = cli.main(["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--trajectory", str(f),
                     "--tank-capacity", "0"])
    assert code == 2 and "--tank-capacity" in capsys.readouterr().err


def test_loopback_robot_follows_a_short_trajectory_through_the_tank(arm):
    pytest.importorskip("abb_robot_client")
    from es_impedance.egm.control import ImpedanceLoop
    from es_impedance.egm.loopback import LoopbackRobot
    from es_impedance.egm.safety import SafetyConfig
    from es_impedance.egm.session import EGMSession

    p0, R0 = arm.forward_kinematics(arm.q_home)
    traj = GoalTrajectory([0.0, 1.5, 2.0], [p0, p0 + [0.0, 0.04, -0.02], p0 + [0.0, 0.04, -0.02]])
    pol = es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0)
    ctrl = CartesianESController(arm, pol, goal=(p0, R0), tank=es.EnergyTank(2.0, 1.0), max_goal_speed=0.1,
                                 feedforward=True)
    ctrl.torque(arm.q_home, np.zeros(7))  # compile outside the timed loop
    old = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    goals = []
    try:
        with EGMSession(0, host="127.0.0.1") as session:
            robot = LoopbackRobot(session.port, robot=arm, max_duration=30.0, lag=0.008)
            try:
                robot.start()
                loop = ImpedanceLoop(ctrl, session, safety=SafetyConfig(hold_after=0.05, start_timeout=3.0))
                loop.start(q_expected=arm.q_home)
                period = SafetyConfig().period

                def on_cycle(lp):
                    lp.controller.set_goal(traj.position(lp.cycles * period))
                    goals.append(lp.controller.goal_position.copy())
                res = loop.run(duration=4.0, handle_sigint=False, on_cycle=on_cycle)
                time.sleep(0.1)
                snap = robot.snapshot()
            finally:
                robot.stop()
    finally:
        sys.setswitchinterval(old)
    assert res.clean, res.reason
    goals = np.array(goals)
    end = traj.positions[-1]
    assert np.linalg.norm(ctrl.goal_position - end) < 1e-9  # the goal reached the end of the trajectory ...
    steps = np.linalg.norm(np.diff(goals, axis=0), axis=1)
    assert steps.max() <= 0.1 * period * (1 + 1e-9)  # ... never faster than the limit ...
    assert ctrl.tank.energy >= 0.0
    assert np.linalg.norm(snap["tool_position"] - end) < 1e-2  # ... and the real (loopback) tool followed (4.5 cm)


def test_tracking_error_is_the_rms_and_max_against_the_target_at_each_time():
    from es_impedance.egm.trajectory import TrackingError

    tr = GoalTrajectory([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    te = TrackingError(tr)
    assert np.isnan(te.rms) and np.isnan(te.max) and te.count == 0
    # the target at t = 0.5 is (0.5, 0, 0): errors 0.3 (behind), 0.4 (sideways) and 0 (on it, held after the end)
    assert te.add(0.5, [0.2, 0.0, 0.0]) == pytest.approx(0.3)
    te.add(0.5, [0.5, 0.4, 0.0])
    te.add(7.0, [1.0, 0.0, 0.0])
    assert te.count == 3
    assert te.rms == pytest.approx(np.sqrt((0.09 + 0.16 + 0.0) / 3)) and te.max == pytest.approx(0.4)
    with pytest.raises(InvalidInputError, match="position"):
        te.add(0.0, [0.0, np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="position"):
        te.add(0.0, [0.0, 0.0])


@pytest.mark.slow
def test_cli_trajectory_reports_the_rms_tracking_error(tmp_path, capsys, arm):
    """`es-impedance yumi --loopback --trajectory` end to end (certification at the quick
    budget, then 2.5 s on the loopback robot): it names the trajectory (not a "goal") when it
    starts, and at the end prints the RMS and largest tracking error and the distance to the
    last target."""
    pytest.importorskip("abb_robot_client")
    p0, _ = arm.forward_kinematics(arm.q_home)
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0), ckpt)
    f = tmp_path / "g.csv"
    GoalTrajectory([0.0, 1.0, 1.5], [p0, p0 + [0.0, 0.03, -0.02], p0 + [0.0, 0.03, -0.02]]).to_csv(f)
    # no --force: the certification (a goal moving at its speed limit) must pass the gate's reader
    code = cli.main(["yumi", "--policy", str(ckpt), "--loopback", "--robot-port", "0", "--trajectory", str(f),
                     "--seconds", "2.5", "--certify-budget", "quick"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "trajectory of 3 points over 1.5 s" in out and "; goal [" not in out
    m = re.search(r"tracking error \|tool - target\(t\)\| \(measured joints, (\d+) cycles\): RMS ([\d.]+) mm, "
                  r"max ([\d.]+) mm", out)
    assert m, out
    cycles, rms, top = int(m.group(1)), float(m.group(2)), float(m.group(3))
    assert cycles > 300 and 0.0 < rms <= top < 36.0  # 36 mm: the whole move; the tool follows it
    last = re.search(r"tool distance to the last target \(measured joints\): ([\d.]+) mm", out)
    assert last and float(last.group(1)) < 5.0, out
