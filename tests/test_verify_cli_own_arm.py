"""``python -m verify P --robot my_arm.urdf [--tool-frame F] [--home Q..] [--armature A..]`` and
``examples/sim_reach.py --robot my_arm.urdf --armature A`` on the UR5e-like URDF of
tests/own_arms.py (no armature in the file): the flags reach load_robot, and no run exits 0
with a check that raised."""

from __future__ import annotations

import importlib.util
import json
import os
import warnings

import pytest

import es_impedance as es
from es_impedance.exceptions import SampledDataWarning
from verify.__main__ import main

import own_arms

UR = str(own_arms.DATA / "ur5e_like.urdf")
EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples")


def _policy(tmp_path):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0), ckpt)
    return str(ckpt)


def _run(argv, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, capsys.readouterr()


def test_robot_flags_are_checked_and_reach_load_robot(tmp_path, capsys):
    """Bad values, and the flags without --robot, are exit 2 naming the flag and what was
    wrong, before any check runs. Fails when a flag is ignored (a wrong --home length or an
    unknown --tool-frame would then load the default and certify)."""
    ckpt = _policy(tmp_path)
    for argv, needles in (
        (["--robot", UR, "--home", "0", "0"], ("home", "expected 6")),
        (["--robot", UR, "--tool-frame", "flange_nope"], ("tool_frame", "'flange_nope'", "'tool0'")),
        (["--robot", UR, "--armature", "-1"], ("--armature", ">= 0")),
        (["--robot", UR, "--armature", "0.1", "0.1"], ("armature",)),
        (["--robot", UR, "--home", "nan", "0", "0", "0", "0", "0"], ("--home", "finite")),
        (["--armature", "0.1"], ("--armature", "only used with --robot")),
    ):
        code, out = _run([ckpt, *argv], capsys)
        assert code == 2, (argv, code, out)
        assert not out.out, (argv, out.out)
        for needle in needles:
            assert needle in out.err, (argv, needle, out.err)


@pytest.mark.slow
def test_own_urdf_with_armature_certifies_and_records_the_flags(tmp_path, capsys):
    """--armature 0.1 --tool-frame tool0 --home (the arm's bent posture): exit 0, the
    controller section PASSES with no check raised, and the certificate's spec records
    the RobotSpec with the flags' values. Fails when the flags do not reach load_robot."""
    ckpt, out = _policy(tmp_path), tmp_path / "c.json"
    home = [str(v) for v in own_arms.UR5E_HOME]
    code, text = _run([ckpt, "--robot", UR, "--armature", "0.1", "--tool-frame", "tool0", "--home", *home,
                       "--budget", "quick", "--json", str(out)], capsys)
    assert code == 0, text.out[-3000:] + text.err[-2000:]
    assert "Controller certificate: PASSED" in text.out and "ERROR" not in text.out
    data = json.loads(out.read_text())
    robot = data["controller"]["spec"]["robot"]
    assert robot["armature"] == [0.1] and robot["tool_frame"] == "tool0" and robot["home"] == list(own_arms.UR5E_HOME)
    assert data["ok"] is True
    assert all(c["passed"] for c in data["controller"]["checks"].values())


@pytest.mark.slow
def test_own_urdf_without_armature_never_passes_a_check_that_raised(tmp_path, capsys):
    """No flags at all (the leaf tool0 and the loader's non-singular home are the
    defaults; no armature): the controller's derived defaults hold the light wrist at
    1 kHz, so the run exits 0; whatever the outcome, no check is an ERROR (an exception)
    and an exit 0 means every condition passed."""
    ckpt, out = _policy(tmp_path), tmp_path / "c.json"
    code, text = _run([ckpt, "--robot", UR, "--budget", "quick", "--json", str(out)], capsys)
    assert code in (0, 1), text.err
    assert "ERROR" not in text.out and "Traceback" not in text.out + text.err
    data = json.loads(out.read_text())
    checks = data["controller"]["checks"]
    assert not [n for n, c in checks.items() if "error" in json.dumps(c.get("details", {})).lower()
                and not c["passed"]]
    assert data["controller"]["spec"]["robot"] == UR
    if code == 0:
        assert data["ok"] is True and all(c["passed"] for c in checks.values())
    assert code == 0  # what the sampled-data defaults on this branch give


def _load_example(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXAMPLES, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_sim_reach_runs_on_the_own_urdf_with_armature(tmp_path, capsys):
    """examples/sim_reach.py --robot ur5e_like.urdf --armature 0.1: the leaf tool frame and
    the default home are used (and printed), both certificates pass, exit 0."""
    ex = _load_example("sim_reach")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        code = ex.main(["--robot", UR, "--armature", "0.1", "--out", str(tmp_path), "--duration", "1.0"])
    out = capsys.readouterr().out
    assert code == 0, out[-3000:]
    assert "tool frame 'tool0'" in out and "mid-range singular" in out and "(holds)" in out
    assert (tmp_path / "ur5e_like_reach.png").stat().st_size > 0


def test_sim_reach_shrinks_a_goal_out_of_reach():
    """The example's goal step from a stretched-out home is out of reach: it shrinks it
    until inverse kinematics converges, so the certificate never meets a goal the arm
    cannot reach. Fails when the example uses the step unchecked."""
    import numpy as np

    ex = _load_example("sim_reach")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = es.load_robot(UR, armature=0.1, home=[0.0, -0.3, 0.3, 0.0, 1.0, 0.0])
    p0, R0 = arm.forward_kinematics(arm.q_home)
    far = np.array([0.0, 0.0, 1.0]) + (p0 / np.linalg.norm(p0)) * 0.2  # 1 m up and outwards
    goal = ex.reachable_goal(arm, p0, R0, far)
    assert np.linalg.norm(goal - p0) < np.linalg.norm(far)
    arm.ik(goal, R0, q0=arm.q_home)  # reachable


@pytest.mark.slow
def test_the_arm_warning_is_one_line_once(tmp_path):
    """`python -m verify --robot` on the URDF without armature loads the arm for the policy
    section and again for the controller: its sampled-data warning is printed once, as one
    line "warning: ..." without a source line. Fails when the warning is repeated or shown
    with Python's default file:line display."""
    import subprocess
    import sys

    ckpt = _policy(tmp_path)
    env = {**os.environ, "PYTHONPATH": os.path.join(os.path.dirname(__file__), "..")}
    res = subprocess.run([sys.executable, "-m", "verify", ckpt, "--robot", UR, "--budget", "quick", "--quiet"],
                         capture_output=True, text=True, env=env, timeout=600)
    warned = [ln for ln in res.stderr.splitlines() if "joint6" in ln]
    assert len(warned) == 1 and warned[0].startswith("warning: ur5e_like: joint(s) 'joint6'"), res.stderr
    assert "SampledDataWarning" not in res.stderr and ".py:" not in res.stderr, res.stderr
