"""Inputs that are what they claim: real float64 arrays and real numbers at the
controller's public surface, an energy tank that stays in [0, capacity] whatever it is
given, ControllerSpec JSON read with a strict schema, the robot/spec conflict of
certify_controller, CLI arguments checked before anything starts or is written, runs whose
scores overflow, and robot files with absurd geometry.

Each case names the argument in its error; each was accepted (silently converted, or
failing later with another error) before these checks.
Why one module of this length: one table of cases per public surface, the same pattern throughout.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.cli import main as cli_main
from es_impedance.exceptions import InvalidInputError, NonFiniteOutputError


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


@pytest.fixture(scope="module")
def policy():
    return es.ESPolicy(3, (8, 8), (4,), seed=0)


@pytest.fixture(scope="module")
def ctrl(arm, policy):
    return CartesianESController(arm, policy)


def _raises(fn, name, error=InvalidInputError):
    with pytest.raises(error, match=f"^{name}"):
        fn()


# ------------------------------------------------------------------ the Cartesian controller
NOT_REAL = {
    "complex": lambda x: np.asarray(x) + 0.5j,
    "bool": lambda x: np.ones(np.shape(x), dtype=bool),
    "str": lambda x: [str(v) for v in np.ravel(x)],
    "object": lambda x: np.array([object()] * np.size(x), dtype=object),
}


@pytest.mark.parametrize("kind", sorted(NOT_REAL))
def test_joint_states_must_be_real_numbers(arm, ctrl, kind):
    """torque(q + 0.5j, 0) equalled torque(q, 0); bool and string joint states ran."""
    q, qd = arm.q_home.copy(), np.zeros(arm.nq)
    bad = NOT_REAL[kind]
    for method in (ctrl.torque, ctrl.storage, ctrl.dissipation, ctrl.terms, ctrl.kinematics):
        _raises(lambda: method(bad(q), qd), "q")
        _raises(lambda: method(q, bad(qd)), "qdot")
    _raises(lambda: ctrl.update(bad(q), qd, 0.004), "q")
    _raises(lambda: arm.check_q(bad(q)), "q")


def test_real_inputs_of_every_real_kind_still_work(arm, ctrl):
    q = arm.q_home
    tau = ctrl.torque(q, np.zeros(7))
    assert np.array_equal(ctrl.torque(q.tolist(), [0] * 7), tau)  # lists, integers
    assert np.array_equal(ctrl.torque(q.astype(np.float32).astype(np.float64), np.zeros(7, np.int64)),
                          ctrl.torque(q.astype(np.float32).astype(np.float64), np.zeros(7)))


@pytest.mark.parametrize("dt", [True, False, "0.004", 0.004j, 0.0, -0.004, math.nan, math.inf, None])
def test_update_needs_a_positive_real_period(arm, ctrl, dt):
    """update(q, qd, True) ran with a 1 s period."""
    _raises(lambda: ctrl.update(arm.q_home, np.zeros(7), dt), "dt")


def test_goals_scales_and_speeds_must_be_real_numbers(arm, policy, ctrl):
    p, R = ctrl.goal_position.copy(), ctrl.goal_rotation.copy()
    _raises(lambda: ctrl.set_goal(p + 0.05j), "position")  # set_goal(p + 0.05j) moved the goal by Re only
    _raises(lambda: ctrl.set_goal([str(v) for v in p]), "position")
    _raises(lambda: ctrl.set_goal([True, False, True]), "position")
    _raises(lambda: ctrl.set_goal(p, R + 0j), "rotation")
    assert np.array_equal(ctrl.goal_position, p)
    for k in ("2", True, 2 + 0j, math.nan, math.inf, 0.0, -1.0, None):
        _raises(lambda: ctrl.set_stiffness_scale(k), "k")
    assert ctrl.stiffness_scale == 1.0 and ctrl.target_stiffness_scale == 1.0
    for name in ("max_goal_speed", "max_goal_angular_speed"):
        for bad in ("1", True, 1j, -1.0, 0.0):
            _raises(lambda: CartesianESController(arm, policy, **{name: bad}), name)


def test_an_overflowing_storage_or_dissipation_is_an_error_not_inf(arm, ctrl):
    """storage(qdot=1e300) returned inf (nan here)."""
    _raises(lambda: ctrl.storage(arm.q_home, np.full(7, 1e300)), "storage", NonFiniteOutputError)
    _raises(lambda: ctrl.dissipation(arm.q_home, np.full(7, 1e300)), "dissipation", NonFiniteOutputError)
    assert math.isfinite(ctrl.storage(arm.q_home, np.full(7, 1.0)))


# ------------------------------------------------------------------ the energy tank
@pytest.mark.parametrize("kwargs, name", [
    ({"capacity": "5"}, "capacity"), ({"capacity": True}, "capacity"), ({"capacity": 5j}, "capacity"),
    ({"capacity": math.nan}, "capacity"), ({"capacity": math.inf}, "capacity"), ({"capacity": 0.0}, "capacity"),
    ({"capacity": 2.0, "initial": "1"}, "initial"), ({"capacity": 2.0, "initial": True}, "initial"),
    ({"capacity": 2.0, "initial": 3.0}, "initial"), ({"capacity": 2.0, "fill_fraction": "0.5"}, "fill_fraction"),
    ({"capacity": 2.0, "fill_fraction": 1.5}, "fill_fraction"),
])
def test_tank_settings_are_real_numbers(kwargs, name):
    _raises(lambda: es.EnergyTank(**kwargs), name)


def test_every_tank_method_keeps_the_level_in_zero_capacity_and_refuses_nan():
    """deposit(-10) left -8 J; credit_dissipation(-100, 1) and deposit(nan) gave a negative
    or NaN tank, and a NaN tank let the goal move unpaid."""
    t = es.EnergyTank(2.0, initial=1.0)
    calls = [
        (lambda: t.deposit(-10.0), "joules"), (lambda: t.deposit(math.nan), "joules"),
        (lambda: t.deposit(math.inf), "joules"), (lambda: t.deposit("1"), "joules"), (lambda: t.deposit(True), "joules"),
        (lambda: t.credit_dissipation(-100.0, 1.0), "power"), (lambda: t.credit_dissipation(math.nan, 1.0), "power"),
        (lambda: t.credit_dissipation(1.0, 0.0), "dt"), (lambda: t.credit_dissipation(1.0, -1.0), "dt"),
        (lambda: t.credit_dissipation(1e300, 1e300), "power, dt"), (lambda: t.withdraw(math.nan), "joules"),
        (lambda: t.withdraw(-math.inf), "joules"), (lambda: t.withdraw("1"), "joules"),
        (lambda: t.can_pay(math.nan), "joules"), (lambda: t.reset("1"), "energy"), (lambda: t.reset(-1.0), "energy"),
    ]
    for call, name in calls:
        _raises(call, name)
        assert t.energy == 1.0 and t.state().deposited == 0.0 and t.state().withdrawn == 0.0
    rng = np.random.default_rng(22)
    for _ in range(3000):  # any sequence of valid calls: 0 <= T <= capacity
        op = int(rng.integers(0, 4))
        x = float(rng.choice([0.0, 1e-300, 1e-12, 0.3, 5.0, 1e300])) * float(rng.choice([1.0, -1.0]))
        if op == 0:
            t.deposit(abs(x))
        elif op == 1:
            t.credit_dissipation(abs(x) if abs(x) < 1e300 else 1.0, 0.004)
        elif op == 2:
            t.withdraw(x)
        else:
            t.can_pay(x)
        assert 0.0 <= t.energy <= t.capacity and all(map(math.isfinite, t.state().to_dict().values()))



def test_a_reset_above_the_capacity_is_refused():
    """reset(energy) takes a level in [0, capacity] only: just above the capacity, far
    above it and inf are refused naming "energy", and the level and counters stay as they
    were; exactly the capacity and 0 are accepted. Fails when reset checks only the lower
    bound (a tank above its capacity pays more than the bound on injected energy)."""
    t = es.EnergyTank(2.0, initial=1.0)
    for bad in (2.0 + 1e-9, 3.0, 1e300, math.inf):
        _raises(lambda: t.reset(bad), "energy")
        assert t.energy == 1.0
    t.reset(2.0)
    assert t.energy == 2.0
    t.reset(0.0)
    assert t.energy == 0.0

# ------------------------------------------------------------------ ControllerSpec JSON
def _spec_dict(**changes):
    d = es.ControllerSpec(robot="yumi_right", rate=250.0, posture={"stiffness": 1.0}).to_dict()
    d.update(changes)
    return d


@pytest.mark.parametrize("changes, name", [
    ({"posture": {"stiffness": 1.0, "q_ref": None, "projected": "false"}}, "posture.projected"),
    ({"posture": {"stiffness": 1.0, "q_ref": None, "projected": 0}}, "posture.projected"),
    ({"gravity_compensation": "true"}, "gravity_compensation"), ({"gravity_compensation": 1}, "gravity_compensation"),
    ({"options": {"goal": [[0.3, 0.0, 0.3], np.eye(3).tolist()]}}, "options.goal"),
    ({"options": {"gravity_compensation": False}}, "options.gravity_compensation"),
    ({"options": {"rot_stiffness": 100.0}}, "options.rot_stiffness"),
    ({"options": {"robot": "panda"}}, "options.robot"), ({"options": {"colour": 1}}, "options"),
    ({"options": {"feedforward": "true"}}, "options.feedforward"),
    ({"options": {"tank": {"capacity": "2"}}}, "options.tank.capacity"),
    ({"options": {"tank": {"capacity": 2.0, "leak": 1}}}, "options.tank"),
    ({"options": {"max_goal_speed": "0.1"}}, "options.max_goal_speed"),
    ({"version": 2}, "spec.version"), ({"version": "1"}, "spec.version"), ({"version": True}, "spec.version"),
    ({"rate": "250"}, "rate"), ({"goal_position": ["0.3", "0", "0.2"]}, "goal_position"),
    ({"joint_damping": "0.1"}, "joint_damping"), ({"joint_damping": True}, "joint_damping"),
    ({"rot_stiffness": "4"}, "rot_stiffness"), ({"posture": {"stiffness": "1"}}, "posture.stiffness"),
    ({"torque_limits": "none"}, "torque_limits"), ({"colour": "red"}, "spec: unknown"),
])
def test_spec_json_is_read_with_a_strict_schema(changes, name):
    """posture.projected: "false" became True (a term that breaks passivity), options.goal
    and options.gravity_compensation overrode the spec's own fields, the version was
    ignored, string numbers were accepted."""
    with pytest.raises(InvalidInputError, match=f"^{name}"):
        es.ControllerSpec.from_json(json.dumps(_spec_dict(**changes)))


def test_spec_json_without_version_or_with_repeated_keys_is_refused():
    d = _spec_dict()
    del d["version"]
    _raises(lambda: es.ControllerSpec.from_dict(d), "spec.version")
    text = json.dumps(_spec_dict()).replace('"rate": 250.0', '"rate": 250.0, "rate": 1000.0')
    _raises(lambda: es.ControllerSpec.from_json(text), "spec: duplicated keys")


def test_a_valid_spec_with_options_round_trips_and_builds(arm, policy):
    spec = es.ControllerSpec(robot="yumi_right", rate=250.0, options={
        "tank": {"capacity": 2.0, "initial": 1.0}, "max_goal_speed": 0.1, "feedforward": True})
    again = es.ControllerSpec.from_json(spec.to_json())
    assert again == spec
    c = again.build(policy, robot=arm)
    assert c.tank.capacity == 2.0 and c.max_goal_speed == 0.1 and c.feedforward


@pytest.mark.parametrize("content", [b"\xff\xfe{\"robot\": 1}", b"[" * 100_000 + b"]" * 100_000, b"{not json",
                                     b'{"rate": 1, "rate": 2}'])
def test_verify_spec_on_a_broken_file_exits_2_with_one_line(tmp_path, capsys, policy, content):
    """python -m verify --spec on a non-UTF-8 or deeply nested file exited 1 (a condition
    failed) with a traceback."""
    from verify.__main__ import main as verify_main

    ckpt, spec = tmp_path / "p.safetensors", tmp_path / "spec.json"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    spec.write_bytes(content)
    code = verify_main([str(ckpt), "--spec", str(spec), "--budget", "quick"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error: --spec: spec")
    if content.startswith(b"[["):
        assert "nested 65 levels deep" in err  # found by a scan, before json.loads recurses


def test_certify_controller_refuses_a_robot_that_conflicts_with_the_spec(policy):
    """certify_controller(pol, robot="panda", spec=<yumi spec>) silently certified the YuMi."""
    import verify

    spec = es.ControllerSpec(robot="yumi_right", rate=250.0)
    _raises(lambda: verify.certify_controller(policy, robot="panda", spec=spec), "robot, spec: conflicting")
    _raises(lambda: verify.certify_controller(policy, robot=es.load_robot("panda"), spec=spec), "robot, spec")
    _raises(lambda: verify.certify_controller(policy, spec=spec, controller_kwargs={"rot_stiffness": 9.0}),
            "controller_kwargs, spec")
    cert = verify.certify_controller(policy, robot="yumi_right", spec=spec, checks=["gravity_compensation"])
    assert cert.robot == "yumi_right"


# ------------------------------------------------------------------ CLI arguments before anything starts
@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("typed") / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), path)
    return path


@pytest.mark.parametrize("extra, needle", [
    (["--events-json", "{missing}/ev.json"], "--events-json: the folder"),
    (["--events-json", "{tmp}"], "--events-json: "),
    (["--certificate", "{missing}/cert.json"], "--certificate: the folder"),
    (["--realtime", "999"], "--realtime: expected a SCHED_FIFO priority"),
    (["--realtime", "0"], "--realtime"), (["--log-level", "BOGUS"], "--log-level: expected one of"),
    (["--loopback-lag", "nan"], "--loopback-lag"), (["--loopback-lag", "-1"], "--loopback-lag"),
    (["--loopback-lag", "5"], "--loopback-lag"), (["--force-range", "0"], "--force-range"),
    (["--torque-range", "nan"], "--torque-range"),
])
def test_yumi_arguments_are_checked_before_anything_starts(tmp_path, capsys, policy_file, extra, needle):
    """yumi --events-json /missing/dir/ev.json was checked only after the run (the arm
    moved, the safety log was lost); --realtime 999, --log-level BOGUS and --loopback-lag
    nan were taken. Each is exit 2 with one line, before a policy is loaded or a process or
    socket started."""
    extra = [a.format(missing=tmp_path / "missing", tmp=tmp_path) for a in extra]
    code = cli_main(["yumi", "--policy", str(policy_file), "--loopback", "--robot-port", "0", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "missing").exists()


def test_eval_refuses_zero_video_episodes_before_evaluating(tmp_path, capsys):
    """eval --video-episodes 0 failed after the evaluation."""
    code = cli_main(["eval", str(tmp_path / "no_run"), "--video", str(tmp_path / "v.gif"), "--video-episodes", "0"])
    err = capsys.readouterr().err
    assert code == 2 and "--video-episodes: expected an integer >= 1" in err  # checked before the run is read
    assert not (tmp_path / "v.gif").exists()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from es_impedance.learn import CEMConfig, train

    out = tmp_path_factory.mktemp("typed") / "run"
    train(out, "block2d", seed=0, iterations=1, task_kwargs={"horizon": 10},
          cem=CEMConfig(num_samples=3, num_elites=2, iterations=1, init_std=0.2))
    return out


@pytest.mark.parametrize("noise", ["1e300", "1.5", "inf", "-0.1"])
def test_eval_refuses_an_absurd_start_noise(tiny_run, capsys, noise):
    """eval --start-noise 1e300 drew every start clipped to the scene's border."""
    code = cli_main(["eval", str(tiny_run), "--start-noise", noise, "--starts", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "start_noise" in err.replace("-", "_"), err


def test_start_noise_is_bounded_by_the_scene():
    from es_impedance.learn import make_task

    _raises(lambda: make_task("block2d", {"start_noise": 1e300}), "start_noise")
    _raises(lambda: make_task("peg", {"initial_joint_noise": 13.0}), "initial_joint_noise")
    _raises(lambda: make_task("peg", {"initial_joint_noise": 1e300}), "initial_joint_noise")
    make_task("block2d", {"start_noise": 1.0})


@pytest.mark.parametrize("args, needle", [
    (["--threads", "0"], "--threads"),
    (["--start-score", "successes", "--success-bonus", "1e308"], "success_bonus"),
    (["--start-noise", "1e300"], "start_noise"),
])
def test_train_refuses_bad_arguments_before_writing(tmp_path, capsys, args, needle):
    """train --threads 0 wrote files before refusing; --success-bonus 1e308 ran into an
    overflow at iteration 5 and left a run that could never be resumed."""
    out = tmp_path / "run"
    code = cli_main(["train", "block2d", "--iterations", "2", "--out", str(out), "--quiet", *args])
    err = capsys.readouterr().err
    assert code == 2 and needle in err, err
    assert not out.exists()


def test_train_refuses_zero_threads_before_writing_also_from_python(tmp_path):
    from es_impedance.learn import train
    from es_impedance.learn.train import check_train_args

    out = tmp_path / "run"
    _raises(lambda: train(out, "block2d", iterations=1, threads=0), "threads")
    _raises(lambda: check_train_args(out, "block2d", threads=True), "threads")
    assert not out.exists()


def test_new_refuses_a_huge_network_and_a_missing_folder(tmp_path, capsys):
    """new --icnn 100000 100000 raised MemoryError; new --out /nonexistent/x/p.safetensors
    created the parent folders."""
    out = tmp_path / "p.safetensors"
    code = cli_main(["new", "--dim", "3", "--icnn", "100000", "100000", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "icnn_hidden: layer widths [100000, 100000]" in err and "parameters" in err
    assert not out.exists()
    missing = tmp_path / "nonexistent" / "x" / "p.safetensors"
    code = cli_main(["new", "--dim", "3", "--out", str(missing)])
    assert code == 2 and "--out: the folder" in capsys.readouterr().err
    assert not (tmp_path / "nonexistent").exists()
    assert cli_main(["new", "--dim", "3", "--out", str(out)]) == 0 and out.exists()


# ------------------------------------------------------------------ recoverable runs
def test_a_run_whose_scores_overflow_stops_before_writing_and_can_be_resumed(tmp_path, monkeypatch):
    """The iteration whose scores are not finite is not written: the directory keeps the
    last good iteration, the error says why and how to start over, and the same call
    afterwards resumes (here: once the overflow is gone) and completes."""
    from es_impedance.learn import CEMConfig, saved_iteration, train
    from es_impedance.learn import scores as scores_mod
    from es_impedance.learn.train import ScoreOverflowError

    kwargs = dict(task_kwargs={"horizon": 10}, cem=CEMConfig(num_samples=3, num_elites=2, iterations=4, init_std=0.2),
                  start_score="worst", success_bonus=1.0)
    out = tmp_path / "run"
    real = scores_mod.StartScore.__call__
    calls = {"n": 0}

    def overflowing(self, result, k):
        calls["n"] += 1
        s = real(self, result, k)
        return s * np.inf if calls["n"] == 3 else s  # iteration 2 overflows

    monkeypatch.setattr(scores_mod.StartScore, "__call__", overflowing)
    with pytest.raises(ScoreOverflowError, match="iteration 2: .* not finite") as info:
        train(out, "block2d", 0, **kwargs)
    assert "start over in a new" in str(info.value) and "holds its first 2 iterations" in str(info.value)
    assert saved_iteration(out) == 2
    before = (out / "state.safetensors").read_bytes()
    monkeypatch.setattr(scores_mod.StartScore, "__call__", real)
    res = train(out, "block2d", 0, **kwargs)
    assert res.resumed_from == 2 and len(res.rows) == 4 and before != (out / "state.safetensors").read_bytes()


def test_a_bonus_that_overflows_the_scores_is_refused_with_the_largest_usable_one():
    from es_impedance.learn.train import MAX_SCORE_BONUS, TrainConfig

    _raises(lambda: TrainConfig(starts=5, start_score="successes", success_bonus=1e308), "success_bonus")
    TrainConfig(starts=5, start_score="successes", success_bonus=MAX_SCORE_BONUS / 5)
    TrainConfig(starts=5, start_score="successes", success_bonus=2000.0)  # the README's


# ------------------------------------------------------------------ robot files
def test_robot_files_with_absurd_geometry_or_reversed_limits_are_refused_by_name(tmp_path):
    """load_robot with an origin of 1e300 raised LinAlgError; reversed limits were reported
    as "no position limits"."""
    import robot_files

    from es_impedance.robots.loader import RobotModelError

    far = robot_files.arm6_urdf().replace('<origin xyz="0.3 0.0 0.0"', '<origin xyz="1e300 0.0 0.0"', 1)
    (tmp_path / "far.urdf").write_text(far)
    with pytest.raises(RobotModelError, match="joint 'joint3' has its origin at \\[1e\\+300"):
        es.load_robot(str(tmp_path / "far.urdf"))
    rev = robot_files.arm6_urdf().replace('lower="-2.0" upper="2.0"', 'lower="2.0" upper="-2.0"', 1)
    (tmp_path / "rev.urdf").write_text(rev)
    with pytest.raises(RobotModelError, match="joint 'joint2' has reversed position limits: lower 2 > upper -2"):
        es.load_robot(str(tmp_path / "rev.urdf"))
    with pytest.raises(RobotModelError, match="origin at \\[1e\\+300"):
        es.load_robot("yumi_right", base_pos=(1e300, 0.0, 0.0))
    _raises(lambda: es.load_robot("yumi_right", base_pos=("1", 0.0, 0.0)), "base_pos")
    assert os.path.exists(tmp_path / "far.urdf")
