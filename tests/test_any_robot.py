"""Everything that takes a robot takes any arm: a user's own URDF (6 revolute joints,
written here) and our Panda, through the controller, the certificate, the CLI and a
closed-loop reach in MuJoCo. Each guarantee is also shown failing on a broken controller.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

import broken_controllers as bc
import es_impedance as es
import robot_files as rf
from es_impedance.control.controller import CartesianESController
from es_impedance.closedloop.simulate import simulate
from verify.__main__ import main as verify_main
from verify.controller import certify_controller

QUICK = dict(examples=12, runs=2, duration=0.6, convergence_duration=2.5, scan=False)


@pytest.fixture(scope="module")
def arm6(tmp_path_factory):
    path = rf.write(tmp_path_factory.mktemp("arm6"), "arm6.urdf", rf.arm6_urdf())
    return es.load_robot(str(path), tool_frame="tool0", home=rf.HOME6)


@pytest.fixture(scope="module")
def panda():
    return es.load_robot("panda")


def test_controller_on_the_user_arm_holds_gravity_at_the_goal(arm6):
    ctrl = CartesianESController(arm6, bc.reasonable_policy())
    assert ctrl.nq == 6
    # At the goal and at rest the law is exactly gravity compensation, = MuJoCo's bias.
    d = arm6.make_mj_data()
    np.testing.assert_allclose(ctrl.torque(arm6.q_home, np.zeros(6)), d.qfrc_bias, atol=1e-10)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        ctrl.torque(np.zeros(7), np.zeros(7))


def test_closed_loop_reach_on_the_user_arm(arm6):
    p0, R0 = arm6.forward_kinematics(arm6.q_home)
    goal = p0 + np.array([0.0, 0.06, -0.04])
    good = CartesianESController(arm6, bc.reasonable_policy(stiffness=300.0, d_min=20.0), goal=(goal, R0))
    traj = simulate(good, arm6.q_home, duration=2.5, rate=1000.0)
    assert traj.ledger_holds
    assert traj.position_error[0] > 0.07 and traj.position_error[-1] < 3e-3, traj.position_error[-1]
    # Broken: no gravity compensation, the same goal is missed (the arm sags).
    sagging = CartesianESController(arm6, bc.reasonable_policy(stiffness=300.0, d_min=20.0), goal=(goal, R0),
                                    gravity_compensation=False)
    bad = simulate(sagging, arm6.q_home, duration=2.5, rate=1000.0, error_estimate=None)
    assert bad.position_error[-1] > 1e-2


def test_certificate_on_the_user_arm(arm6):
    cert = certify_controller(bc.correct_plain(arm6), seed=0, **QUICK)
    assert cert.ok, cert
    broken = certify_controller(bc.missing_gravity(arm6), seed=0, **QUICK)
    assert not broken.ok and not broken.checks["gravity_compensation"].passed


def test_certificate_on_the_panda_and_a_broken_controller(panda):
    assert certify_controller(bc.correct_plain(panda), seed=0, **QUICK).ok
    for make in (bc.missing_gravity, bc.projected_posture, bc.flip_rotation):
        cert = certify_controller(make(panda), seed=0, **QUICK)
        assert not cert.ok, make.__name__
        for name in bc.FLAGGED_BY[make.__name__]:
            assert not cert.checks[name].passed, (make.__name__, name)


def _stiff_policy():
    return es.ESPolicy(3, (8, 8), (4,), eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)


def test_verify_cli_with_robot_panda(tmp_path, capsys):
    ckpt, out = tmp_path / "p.safetensors", tmp_path / "c.json"
    es.save_policy(_stiff_policy(), ckpt)
    assert verify_main([str(ckpt), "--robot", "panda", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["ok"] is True and report["controller"]["robot"] == "panda"
    # The untrained default policy (S = 0.1 N/m) is slow to converge on the Panda, but
    # convergence speed is a diagnostic, not a condition of the proof (issue 9): exit 0.
    soft = tmp_path / "soft.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,)), soft)
    assert verify_main([str(soft), "--robot", "panda", "--budget", "quick"]) == 0
    # A broken controller on the Panda (no gravity compensation), given as a ControllerSpec: exit 1.
    broken = tmp_path / "no_gravity.json"
    broken.write_text(json.dumps(es.ControllerSpec(robot="panda", gravity_compensation=False).to_dict()))
    assert verify_main([str(ckpt), "--spec", str(broken), "--budget", "quick", "--json", str(out)]) == 1
    checks = json.loads(out.read_text())["controller"]["checks"]
    assert checks["gravity_compensation"]["passed"] is False


def test_verify_cli_with_a_robot_spec_file(tmp_path):
    # A user's arm on the command line: its RobotSpec as JSON (file, tool frame, home).
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    spec = es.RobotSpec(name="arm6", file=str(path), tool_frame="tool0", home=rf.HOME6)
    spec_file = tmp_path / "arm6.json"
    spec_file.write_text(spec.to_json())
    assert es.load_robot(str(spec_file)).spec == spec
    ckpt, out = tmp_path / "p.safetensors", tmp_path / "c.json"
    es.save_policy(_stiff_policy(), ckpt)
    assert verify_main([str(ckpt), "--robot", str(spec_file), "--budget", "quick", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["controller"]["robot"] == "arm6"


# ---------------------------------------------------------------------------- nq != 7
def test_fewer_than_six_joints_names_the_uncontrollable_directions(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    arm4 = es.load_robot(path, tool_frame="tool0", joints=["joint1", "joint2", "joint3", "joint5"],
                         home=[0.0, 0.6, -1.4, 0.9])
    with pytest.warns(UserWarning, match=r"arm6 \(4 joints\): at q_home the tool cannot move in 2 Cartesian"):
        ctrl = CartesianESController(arm4, bc.reasonable_policy())
    D = ctrl.uncontrollable
    assert D.shape == (2, 6)
    J = arm4.jacobian(arm4.q_home)
    np.testing.assert_allclose(D @ J, 0.0, atol=1e-10)  # no joint velocity moves the tool along them
    np.testing.assert_allclose(D @ D.T, np.eye(2), atol=1e-12)
    # The law still runs and holds the arm at home against gravity.
    np.testing.assert_allclose(ctrl.torque(arm4.q_home, np.zeros(4)), arm4.make_mj_data().qfrc_bias, atol=1e-10)


def test_six_joints_have_no_null_space_and_seven_have_one(arm6, panda):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = CartesianESController(arm6, bc.reasonable_policy())
        assert ctrl.uncontrollable.shape == (0, 6) and ctrl.null_space_dim == 0
        assert CartesianESController(panda, bc.reasonable_policy()).null_space_dim == 1
    with pytest.raises(ValueError, match=r"posture: projected=True .* no null space"):
        bc.projected_posture(arm6)


def test_two_joints_are_refused(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    arm2 = es.load_robot(path, tool_frame="link2", joints=["joint1", "joint2"])
    with pytest.raises(ValueError, match=r"robot: expected an arm with at least 3 joints.*with 2"):
        CartesianESController(arm2, bc.reasonable_policy())


# ---------------------------------------------------------------------------- EGM / torque loop
@pytest.mark.parametrize("which, mode", [("panda", "admittance"), ("arm6", "torque"), ("arm6", "admittance")])
def test_egm_and_torque_loops_run_any_arm(which, mode, panda, arm6):
    from es_impedance.egm.control import ImpedanceLoop
    from es_impedance.egm.simulated_arm import MuJoCoEGMTransport, MuJoCoTorqueTransport, SimulatedArm

    arm = panda if which == "panda" else arm6
    p0, R0 = arm.forward_kinematics(arm.q_home)
    policy = es.ESPolicy(3, (8, 8), (4,), eta_init=300.0, eta_bounds=(1e-3, 1000.0), d_min=30.0)
    ctrl = CartesianESController(arm, policy, goal=(p0 + np.array([0.03, -0.03, -0.02]), R0))
    sim = SimulatedArm(arm)
    transport = MuJoCoEGMTransport(sim) if mode == "admittance" else MuJoCoTorqueTransport(sim)
    loop = ImpedanceLoop(ctrl, transport, mode=mode)
    loop.start(q_expected=arm.q_home)
    res = loop.run(duration=3.0, handle_sigint=False)
    assert res.reason == "duration" and res.clean
    p, _ = sim.tool_pose()
    assert np.linalg.norm(p - ctrl.goal_position) < 3e-3, np.linalg.norm(p - ctrl.goal_position)


# ---------------------------------------------------------------------------- peg task and training
def test_peg_on_the_panda_puts_the_hole_under_the_tool():
    from es_impedance.envs.peg import PegInHole, hole_under_tool

    env = PegInHole(robot="panda")
    p_home, _ = env.robot.forward_kinematics(env.robot.q_home)  # the control frame: the peg tip
    hole = np.array(env.config.hole_position)
    assert np.abs(hole[:2] - p_home[:2]).max() <= 5e-4 and hole == pytest.approx(hole_under_tool("panda"))
    assert hole_under_tool("yumi_right") == (0.38, -0.2, 0.0)  # YuMi keeps its documented hole
    # The peg hangs along the flange axis: MuJoCo's tip site and Pinocchio's tip frame agree.
    d = mujoco.MjData(env.model)
    d.qpos[:] = env.q_start
    mujoco.mj_forward(env.model, d)
    np.testing.assert_allclose(d.site("peg_tip").xpos, env.robot.forward_kinematics(env.q_start)[0], atol=1e-9)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[:3], env.tip_start - env.tip_goal, atol=1e-6)  # start 0.1 m beside, 0.14 m above


def test_train_peg_on_the_panda_from_the_cli(tmp_path, capsys):
    from es_impedance.cli import main

    out = tmp_path / "peg_panda"
    rc = main(["train", "peg", "--robot", "panda", "--iterations", "1", "--num-samples", "3", "--num-elites", "2",
               "--out", str(out), "--quiet", "--paper"])  # --paper: one nominal start (no noise in task_kwargs)
    assert rc == 0
    assert json.loads((out / "run.json").read_text())["config"]["task_kwargs"] == {"robot": "panda"}
    assert es.load_policy(out / "final.safetensors").num_params == 1236
    capsys.readouterr()
    assert main(["train", "block2d", "--robot", "panda", "--iterations", "1", "--out", str(tmp_path / "b")]) == 2
    assert "--robot: only the peg task runs on an arm" in capsys.readouterr().err
