"""Validated CEM means (``train(..., validation=V)``, ``--validation``): every iteration's
mean scored on the same V validation starts, the best one delivered as validated.safetensors.

The reference here is independent of the training loop: the CEM means are read back from
the saved state after each iteration and rolled out on the validation starts directly."""

from __future__ import annotations

import json

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.envs.rollout import prepare_population, rollout_starts
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEMConfig, read_log, train
from es_impedance.learn.evaluate import load_run_policy
from es_impedance.learn.run_dir import _read_state_file
from es_impedance.learn.tasks import make_policy, make_task
from es_impedance.learn.train import iteration_starts
from es_impedance.learn.validation import evaluation_starts, validation_starts

TASK = {"horizon": 60, "start_noise": 0.05}
CEM_SMALL = CEMConfig(num_samples=4, num_elites=2, init_std=0.25, iterations=4, min_std=0.02)
V = 3


def _means_by_iteration(tmp_path):
    """The CEM mean each iteration drew its samples around (read from the saved state),
    the last one being the final mean, and the run's result."""
    out = tmp_path / "run"
    means = [make_policy("block2d", 5).get_params()]
    for _ in range(CEM_SMALL.iterations):
        res = train(out, "block2d", 5, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V, stop_after=1)
        means.append(_read_state_file(out)[1]["mean"].copy())
    return out, means, res


def _score(theta, starts):
    env = make_task("block2d", TASK)
    r = rollout_starts(env, prepare_population(make_policy("block2d", 0), theta[None], 2, "block2d"), starts)
    return float(r.success.mean()), float(r.returns.mean())


def test_the_validated_mean_is_the_best_mean_on_the_validation_starts(tmp_path):
    out, means, res = _means_by_iteration(tmp_path)
    env = make_task("block2d", TASK)
    starts = validation_starts(env, 5, V)
    scores = [_score(m, starts) for m in means]
    rows = read_log(out)
    # the logged validation of iteration k is the mean before its update
    for k, row in enumerate(rows):
        assert (row["validation_success_rate"], row["validation_return"]) == pytest.approx(scores[k], rel=1e-12)
    k_best = max(range(len(scores)), key=lambda k: scores[k])  # first of the best on a tie
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validated_mean"]["validation"]["iteration"] == k_best
    assert np.array_equal(es.load_policy(out / "validated.safetensors").get_params(), means[k_best])
    assert np.array_equal(res.validated_params, means[k_best])
    assert np.array_equal(es.load_policy(out / "final.safetensors").get_params(), means[-1])
    assert summary["deliverable"].startswith("validated.safetensors")
    # evaluated on the fresh starts like the other checkpoints
    fresh = evaluation_starts(env, 5)
    assert summary["validated_mean"]["fresh_starts"]["success_rate"] == pytest.approx(_score(means[k_best], fresh)[0])


def test_validation_starts_are_apart_from_training_and_evaluation_starts():
    env = make_task("block2d", TASK)
    val = validation_starts(env, 0, 20)
    assert val.shape == (20, 2) and np.array_equal(val, validation_starts(env, 0, 20))
    others = [evaluation_starts(env, 0)] + [iteration_starts(env, 0, k, 20) for k in range(50)]
    assert not any(np.isclose(val[:, None, :], o[None], atol=1e-12).all(-1).any() for o in others)
    exact = make_task("block2d", {"start": "default,upper_left,right"})
    assert np.array_equal(validation_starts(exact, 0, 20), exact.nominal_starts())


def test_an_interrupted_validated_run_resumes_to_the_uninterrupted_one(tmp_path):
    ref = train(tmp_path / "ref", "block2d", 1, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V)
    out = tmp_path / "cut"
    train(out, "block2d", 1, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V, stop_after=2)
    res = train(out, "block2d", 1, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V)
    assert res.resumed_from == 2
    assert np.array_equal(res.validated_params, ref.validated_params)
    assert res.validated_evaluation == ref.validated_evaluation
    with pytest.raises(InvalidInputError, match="different run"):  # validation is part of the run's identity
        train(out, "block2d", 1, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V + 1)


def test_without_validation_there_is_no_validated_checkpoint(tmp_path):
    out = tmp_path / "run"
    res = train(out, "block2d", 1, cem=CEMConfig(num_samples=4, num_elites=2, iterations=2), task_kwargs=TASK)
    assert res.validated_params is None and not (out / "validated.safetensors").exists()
    assert all(r["validation_success_rate"] is None for r in read_log(out))
    assert load_run_policy(out)[2] == "final"  # the deliverable of a run without validation
    with pytest.raises(InvalidInputError, match="without validation"):
        load_run_policy(out, "validated")
    with pytest.raises(InvalidInputError, match="validation"):
        train(None, "block2d", 1, validation=-1)


def test_cli_validation_defaults_and_errors(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "block2d", "--out", str(out), "--iterations", "2", "--num-samples", "4", "--num-elites", "2",
            "--quiet", "--validation", "2"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "the deliverable is validated.safetensors" in text
    assert json.loads((out / "run.json").read_text())["config"]["validation"] == 2
    assert load_run_policy(out)[2] == "validated"
    assert main(["train", "block2d", "--out", str(tmp_path / "bad"), "--validation", "-1"]) == 2
    assert "--validation" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    from es_impedance.cli import build_parser

    ns = build_parser().parse_args(["train", "block2d", "--out", "x"])
    assert ns.validation is None  # resolved per task: block2d 20, peg 0, --paper 0


def test_the_selection_rule_insertions_first_then_return_first_on_a_tie():
    from es_impedance.learn.validation import better as _better

    none = {"iteration": None, "success_rate": None, "return": None}
    kept = {"iteration": 3, "success_rate": 0.9, "return": -2000.0}
    assert _better({"success_rate": 0.0, "return": -9e9}, none)  # the first mean is always a candidate
    assert _better({"success_rate": 0.95, "return": -3000.0}, kept)  # more insertions beat a higher return
    assert not _better({"success_rate": 0.85, "return": -1000.0}, kept)
    assert _better({"success_rate": 0.9, "return": -1999.0}, kept)
    assert not _better({"success_rate": 0.9, "return": -2000.0}, kept)  # a tie keeps the earlier mean


def test_validation_every_n_iterations_over_several_scenes(tmp_path):
    """Two scenes (two start distributions of the block) validated every 2nd iteration: the
    kept mean is the best of the due iterations' means and the final one, scored over both."""
    scenes = [TASK, {**TASK, "start": "upper_left"}]
    out = tmp_path / "run"
    means = [make_policy("block2d", 5).get_params()]
    for _ in range(CEM_SMALL.iterations):
        train(out, "block2d", 5, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V, validation_every=2,
              validation_scenes=scenes, stop_after=1)
        means.append(_read_state_file(out)[1]["mean"].copy())
    envs = [make_task("block2d", sc) for sc in scenes]
    starts = [validation_starts(e, 5, V) for e in envs]
    assert not np.array_equal(starts[0], starts[1])

    def both(theta):
        res = [rollout_starts(e, prepare_population(make_policy("block2d", 0), theta[None], 2, "block2d"), st)
               for e, st in zip(envs, starts)]
        return (float(np.concatenate([r.success for r in res]).mean()),
                float(np.concatenate([r.returns for r in res]).mean()))

    due = [0, 2, CEM_SMALL.iterations]  # every 2nd iteration, then the final mean
    rows = read_log(out)
    assert [r["validation_return"] is not None for r in rows] == [k % 2 == 0 for k in range(CEM_SMALL.iterations)]
    scores = {k: both(means[k]) for k in due}
    for k in due[:-1]:
        assert (rows[k]["validation_success_rate"], rows[k]["validation_return"]) == pytest.approx(scores[k], rel=1e-12)
    k_best = max(due, key=lambda k: scores[k])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validated_mean"]["validation"]["iteration"] == k_best
    assert summary["validated_mean"]["validation"]["scenes"] == scenes
    assert np.array_equal(es.load_policy(out / "validated.safetensors").get_params(), means[k_best])
    with pytest.raises(InvalidInputError, match="validation_every"):
        train(None, "block2d", 1, validation=2, validation_every=0)
    with pytest.raises(InvalidInputError, match="strat"):  # a scene's settings are checked before anything runs
        train(tmp_path / "bad", "block2d", 1, validation=2, validation_scenes=[{"strat": 1}])
    assert not (tmp_path / "bad").exists()


def test_peg_hole_scenes():
    from es_impedance.envs.peg_scene import PHYSICAL_HOLE, hole_scene

    kw = {"initial_joint_noise": 0.1, **PHYSICAL_HOLE}
    assert hole_scene(kw, "sim") == {"initial_joint_noise": 0.1}
    assert hole_scene({"initial_joint_noise": 0.1}, "physical") == kw
    with pytest.raises(InvalidInputError, match="hole"):
        hole_scene(kw, "square")


def test_a_final_mean_that_validates_best_is_the_delivered_file(tmp_path):
    # validation_every beyond the run: the candidates are iteration 0's mean and the final mean
    out = tmp_path / "run"
    res = train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, starts=2, validation=V, validation_every=10)
    env = make_task("block2d", TASK)
    starts = validation_starts(env, 0, V)
    first, final = make_policy("block2d", 0).get_params(), es.load_policy(out / "final.safetensors").get_params()
    assert _score(final, starts) > _score(first, starts)  # the case this test is about
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validated_mean"]["validation"]["iteration"] == CEM_SMALL.iterations
    assert np.array_equal(es.load_policy(out / "validated.safetensors").get_params(), final)
    assert np.array_equal(res.validated_params, final)
