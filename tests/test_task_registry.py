"""The task registry is the single source: gymnasium's ids, envs' lazy names, the CLI's
task choices and options, evaluation, plots and the baselines read the TaskSpecs; a task
added by ONE module (tests/plugins/task_pointmass.py) works end to end: gym.make, the
rollout driver, ``es-impedance train`` and ``eval`` (in-process and through
``ES_IMPEDANCE_PLUGINS`` in a fresh interpreter), and a resume."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from dataclasses import fields

import gymnasium as gym
import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.envs import registration
from es_impedance.envs.registration import TaskOption, TaskSpec, register_task, task_spec, task_specs, unregister_task
from es_impedance.envs.rollout import prepare_population, run_episodes
from es_impedance.envs.task import Task
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import make_policy, make_task, read_log, train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = os.path.join(ROOT, "tests")
PLUGIN = "plugins.task_pointmass"


@pytest.fixture
def pointmass():
    """The plugin task, registered for the test and removed after it."""
    module = importlib.import_module(PLUGIN)
    register_task(module.SPEC, replace=True)
    yield module
    unregister_task(module.NAME)


def _run(args, **env_changes) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, TESTS, os.environ.get("PYTHONPATH", "")])}
    env.update(env_changes)
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=600, cwd=ROOT)


# ---------------------------------------------------------------------- the built-in tasks
def test_every_list_of_tasks_is_derived_from_the_registry(capsys):
    from es_impedance import envs
    from es_impedance.learn.baselines.ppo import ppo_tasks
    from es_impedance.learn.tasks import TASKS

    specs = task_specs()
    names = [s.name for s in specs]
    assert names[:2] == ["block2d", "peg"]
    assert list(TASKS) == names
    assert dict(registration.ENV_IDS) == {i: s.env for s in specs for i in (s.gym_id, s.nominal_gym_id)}
    for s in specs:
        assert gym.spec(s.gym_id).entry_point == gym.spec(s.nominal_gym_id).entry_point == s.env
        cls = registration.load(s.env)
        assert getattr(envs, cls.__name__) is cls and getattr(envs, s.config_class.__name__) is s.config_class
        assert issubclass(cls, Task)
        assert s.noise_field in {f.name for f in fields(s.config_class)}
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "{" + ",".join(names) + "}" in capsys.readouterr().out  # the CLI's task choices
    assert set(ppo_tasks()) == {"block2d", "peg"}


@pytest.mark.parametrize("name", ["block2d", "peg"])
def test_a_task_spec_agrees_with_its_environment(name):
    spec = task_spec(name)
    env = make_task(name, {"horizon": 3, spec.noise_field: 0.01})
    assert env.dim == spec.policy_kwargs["dim"] == make_policy(name).dim
    assert spec.start_noise(env.config) == 0.01 and registration.task_spec_for(env) is spec
    assert env.nominal_starts().shape[0] == spec.nominal_start_count(env.config)
    plane = registration.load(spec.plot_plane)(env)
    assert np.allclose(plane["goal"], env.goal_point)


def test_registration_refuses_what_it_cannot_use():
    spec = task_spec("block2d")
    with pytest.raises(InvalidInputError, match="already registered"):
        register_task(spec)
    with pytest.raises(InvalidInputError, match="already registered"):  # another name, the same gym id
        register_task(TaskSpec(**{**{f.name: getattr(spec, f.name) for f in fields(TaskSpec)}, "name": "block3d"}))
    assert "block3d" not in registration.task_names()
    with pytest.raises(InvalidInputError, match="name"):
        TaskSpec("Block 2D", "x/Y-v0", "m:C", "m:D", {}, 0.1)
    with pytest.raises(InvalidInputError, match="robust_validation_scenes"):
        TaskSpec("t", "x/Y-v0", "m:C", "m:D", {}, 0.1, robust_validation_scenes=("round",),
                 scenes=task_spec("peg").scenes)
    with pytest.raises(InvalidInputError, match="flag"):
        TaskOption("start")
    with pytest.raises(InvalidInputError, match="task: expected one of 'block2d', 'peg'"):
        task_spec("cartpole")


def test_a_task_that_lacks_a_hook_says_which():
    class Half(Task):  # broken fixture: a task without its batched hooks
        dim, horizon = 2, 5

    with pytest.raises(NotImplementedError, match="Half.check_starts"):
        run_episodes(Half(), prepare_population(make_policy("block2d"), make_policy("block2d").get_params(), 2, "x"),
                     np.zeros((1, 2)))


# ---------------------------------------------------------------------- a task in one module
def test_a_task_from_one_module_works_through_gym_and_the_rollout_driver(pointmass):
    env = gym.make(pointmass.SPEC.nominal_gym_id, horizon=5)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4,) and np.allclose(obs[:2], (0.3, -0.2))
    assert gym.make(pointmass.GYM_ID).spec.max_episode_steps == pointmass.HORIZON  # the plugin's registered T
    obs, r, terminated, truncated, info = env.step(np.array([-1.0, 1.0]))
    assert r < 0 and not terminated and not truncated and info["distance"] < np.hypot(0.3, 0.2)
    # the batched episode equals the gymnasium episode (same physics in the same order)
    task = pointmass.PointMass(horizon=5)
    policy = make_policy(pointmass.NAME, seed=1)
    batched = task.rollout_population(policy, policy.get_params()[None], record=True)
    task.reset(seed=0)
    total, x = 0.0, task.nominal_starts()[0]
    v = np.zeros(2)
    for _ in range(5):
        obs, r, *_ = task.step(policy.action(x, v))
        x, v, total = obs[:2], obs[2:], total + r
    assert batched.returns[0] == pytest.approx(total, rel=1e-12)
    assert registration.task_spec_for(task).name == pointmass.NAME


def test_a_task_from_one_module_trains_and_evaluates_from_the_cli_and_resumes(pointmass, tmp_path, capsys):
    out, full = tmp_path / "run", tmp_path / "full"
    argv = ["train", pointmass.NAME, "--iterations", "2", "--quiet", "--threads", "1"]
    assert main([*argv, "--out", str(full)]) == 0
    stored = json.loads((full / "run.json").read_text())["config"]
    assert stored["task"] == pointmass.NAME and stored["task_kwargs"] == {"start_noise": 0.02} and stored["starts"] == 2
    final = es.load_policy(full / "final.safetensors")
    assert final.num_params == make_policy(pointmass.NAME).num_params
    assert not np.array_equal(final.get_params(), make_policy(pointmass.NAME).get_params())  # it learned something
    # interrupted after one iteration, resumed by the same command: the same files
    train(out, pointmass.NAME, 0, 2, stop_after=1, task_kwargs={"start_noise": 0.02}, starts=2,
          cem=es.learn.CEMConfig(init_std=0.3, min_std=0.02, iterations=2))
    assert main([*argv, "--out", str(out)]) == 0
    assert "resumed" in capsys.readouterr().out
    assert (out / "final.safetensors").read_bytes() == (full / "final.safetensors").read_bytes()
    assert [r["mean_return"] for r in read_log(out)] == [r["mean_return"] for r in read_log(full)]
    assert main(["eval", str(full), "--starts", "3"]) == 0
    assert f"{pointmass.NAME} final: success" in capsys.readouterr().out
    assert main(["eval", str(full), "--plot", str(tmp_path / "x.png")]) == 2  # no plot plane: refused first
    assert "no plot_plane" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
    # a built-in task's option is refused for the plugin task, naming its owner
    assert main(["train", pointmass.NAME, "--hole", "physical", "--out", str(tmp_path / "bad")]) == 2
    assert "--hole: only the peg task has a hole" in capsys.readouterr().err


def test_the_command_line_loads_task_plugins_from_the_environment(tmp_path):
    out = tmp_path / "run"
    r = _run([sys.executable, "-m", "es_impedance.cli", "train", "pointmass", "--iterations", "2", "--quiet",
              "--threads", "1", "--out", str(out)], ES_IMPEDANCE_PLUGINS=PLUGIN)
    assert r.returncode == 0, r.stderr
    assert "pointmass seed 0: final mean return" in r.stdout and (out / "final.safetensors").exists()
    # without the variable the task is unknown (the control), and a plugin that does not import is named
    r = _run([sys.executable, "-m", "es_impedance.cli", "train", "pointmass", "--out", str(tmp_path / "x")],
             ES_IMPEDANCE_PLUGINS="")
    assert r.returncode == 2 and "invalid choice: 'pointmass'" in r.stderr
    r = _run([sys.executable, "-m", "es_impedance.cli", "train", "block2d", "--out", str(tmp_path / "y")],
             ES_IMPEDANCE_PLUGINS="plugins.task_missing")
    assert r.returncode == 2 and "ES_IMPEDANCE_PLUGINS: cannot import the plugin 'plugins.task_missing'" in r.stderr
    # gymnasium's "module:id" form imports the plugin module first
    r = _run([sys.executable, "-c", f"import gymnasium as gym; e = gym.make('{PLUGIN}:es_impedance_tests/PointMass-v0');"
              "print(e.reset(seed=0)[0].shape)"])
    assert r.returncode == 0 and r.stdout.strip() == "(4,)", r.stderr
