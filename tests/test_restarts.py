"""CEM with restarts (es_impedance/learn/restarts.py): the screening scores against separate
runs, the choice, the chosen line against one uninterrupted run, the run directory it
leaves, resuming, refusals and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEMConfig, train
from es_impedance.learn.evaluate import load_run_policy
from es_impedance.learn.restarts import RESTART_SEED_STRIDE, RESTARTS_FILE, RestartsRecord, train_with_restarts

# the three named starts, short episodes, a loose distance criterion: scores differ between seeds
TASK = {"start": "default,upper_left,right", "horizon": 40, "success_criterion": "distance", "success_distance": 0.3}
KW = dict(starts=3, task_kwargs=TASK, cem=CEMConfig(num_samples=6, num_elites=2, init_std=0.5), validation=0,
          start_score="successes", success_bonus=100.0)
SEED = 3


@pytest.fixture(scope="module")
def restarted(tmp_path_factory):
    out = tmp_path_factory.mktemp("restarts") / "run"
    return out, train_with_restarts(out, "block2d", SEED, restarts=3, screen_iterations=1, iterations=3, **KW)


def test_the_best_screened_candidate_is_run_on_as_one_uninterrupted_run(restarted):
    out, run = restarted
    seeds = [SEED + RESTART_SEED_STRIDE * r for r in range(3)]
    screens = [train(None, "block2d", s, 1, **KW).best_return for s in seeds]
    assert len(set(screens)) == 3                       # the choice is not decided by a tie
    assert [c.screen_score for c in run.record.candidates] == pytest.approx(screens, rel=1e-12)
    assert [c.seed for c in run.record.candidates] == seeds
    assert run.record.chosen == int(np.argmax(screens))
    chosen = seeds[run.record.chosen]
    plain = train(None, "block2d", chosen, 3, **KW)
    np.testing.assert_array_equal(run.result.final_params, plain.final_params)
    np.testing.assert_array_equal(run.result.best_params, plain.best_params)
    assert len(run.result.rows) == 3


def test_out_is_a_readable_run_with_its_record(restarted):
    out, run = restarted
    assert RestartsRecord.from_dict(json.loads((out / RESTARTS_FILE).read_text())) == run.record
    assert json.loads((out / "run.json").read_text())["config"]["seed"] == run.record.candidates[run.record.chosen].seed
    _, policy, _ = load_run_policy(out, "final")
    np.testing.assert_array_equal(policy.get_params(), run.result.final_params)
    assert not (out / "state.safetensors").exists()     # the candidate resumes, not the copy
    assert len(json.loads((out / "summary.json").read_text())) > 0
    # the unchosen candidates stopped at the screening
    for c in run.record.candidates:
        rows = (out / c.run / "log.jsonl").read_text().splitlines()
        assert len(rows) == (3 if c.index == run.record.chosen else 1)


def test_the_same_call_resumes_without_training_again(restarted):
    out, run = restarted
    again = train_with_restarts(out, "block2d", SEED, restarts=3, screen_iterations=1, iterations=3, **KW)
    assert again.record == run.record
    # the screening score is the best of the first screen_iterations rows, not of the whole line
    assert run.result.best_return > run.record.candidates[run.record.chosen].screen_score
    assert again.result.resumed_from == 3
    np.testing.assert_array_equal(again.result.final_params, run.result.final_params)


def test_an_interrupted_screening_resumes(restarted, tmp_path):
    _, run = restarted
    out = tmp_path / "run"

    def interrupt(row, total):
        if row["candidate"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_with_restarts(out, "block2d", SEED, restarts=3, screen_iterations=1, iterations=3, progress=interrupt,
                            **KW)
    assert RestartsRecord.from_dict(json.loads((out / RESTARTS_FILE).read_text())).chosen == -1
    again = train_with_restarts(out, "block2d", SEED, restarts=3, screen_iterations=1, iterations=3, **KW)
    assert again.record == run.record
    np.testing.assert_array_equal(again.result.final_params, run.result.final_params)


def test_bad_restarts_are_refused(restarted, tmp_path):
    out, _ = restarted
    with pytest.raises(InvalidInputError, match="restarts"):
        train_with_restarts(tmp_path / "a", "block2d", restarts=1, screen_iterations=1, iterations=3, **KW)
    with pytest.raises(InvalidInputError, match="screen_iterations"):
        train_with_restarts(tmp_path / "b", "block2d", restarts=2, screen_iterations=3, iterations=3, **KW)
    with pytest.raises(InvalidInputError, match="stop_after"):
        train_with_restarts(tmp_path / "c", "block2d", restarts=2, screen_iterations=1, iterations=3, stop_after=1, **KW)
    # a bad train argument is refused before anything is written
    with pytest.raises(InvalidInputError, match="start_noise"):
        train_with_restarts(tmp_path / "d", "block2d", restarts=2, screen_iterations=1, iterations=3,
                            **{**KW, "task_kwargs": {**TASK, "start_noise": -1.0}})
    with pytest.raises(InvalidInputError, match="start_score"):
        train_with_restarts(tmp_path / "e", "block2d", restarts=2, screen_iterations=1, iterations=3,
                            **{**KW, "start_score": "median"})
    assert not (tmp_path / "d").exists() and not (tmp_path / "e").exists()
    # another number of restarts on the same directory
    with pytest.raises(InvalidInputError, match="restarts=3"):
        train_with_restarts(out, "block2d", SEED, restarts=2, screen_iterations=1, iterations=3, **KW)
    # a plain run is not a run with restarts, and a plain train does not touch a run with restarts
    plain = tmp_path / "plain"
    train(plain, "block2d", 0, 1, **KW)
    with pytest.raises(InvalidInputError, match=RESTARTS_FILE):
        train_with_restarts(plain, "block2d", restarts=2, screen_iterations=1, iterations=3, **KW)
    with pytest.raises(InvalidInputError, match="a run with restarts"):
        train(out, "block2d", SEED, 3, **KW)
    assert not any(p.name.startswith("a") or p.name.startswith("b") for p in tmp_path.iterdir() if p.is_dir()
                   and any(p.iterdir()))


def test_cli_restarts(tmp_path, capsys):
    from es_impedance.cli import main

    small = ["--num-samples", "4", "--num-elites", "2", "--quiet", "--validation", "0", "--start", "default,right",
             "--start-noise", "0"]
    out = tmp_path / "r"
    assert main(["train", "block2d", "--restarts", "2", "--screen-iterations", "1", "--iterations", "2",
                 "--out", str(out), *small]) == 0
    text = capsys.readouterr().out
    assert "restarts: screening scores after 1 iterations r0" in text and (out / RESTARTS_FILE).exists()
    assert "final mean on the 2 training starts (no start noise)" in text and "best.safetensors" in text
    record = RestartsRecord.from_dict(json.loads((out / RESTARTS_FILE).read_text()))
    assert record.restarts == 2 and (out / "final.safetensors").exists()
    assert main(["train", "block2d", "--paper", "--restarts", "2", "--out", str(tmp_path / "p"), *small[:5]]) == 2
    assert "--restarts" in capsys.readouterr().err and not (tmp_path / "p").exists()
    assert main(["train", "block2d", "--restarts", "2", "--screen-iterations", "2", "--iterations", "2",
                 "--out", str(tmp_path / "s"), *small]) == 2
    assert "--screen-iterations" in capsys.readouterr().err and not (tmp_path / "s").exists()


def test_the_progress_line_names_the_candidate():
    import io

    from es_impedance.learn.cli_train import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar("block2d seed 0", stream)
    row = {"iteration": 0, "wall_s": 0.5, "mean_return": -1.0, "best_return": -0.5, "success_rate": 0.0,
           "success_distance_rate": 0.0, "mean_policy_success": False}
    bar({**row, "candidate": 2}, 40)
    bar(row, 40)
    first, second = stream.getvalue().splitlines()
    assert first.startswith("block2d seed 0 candidate r2 [") and second.startswith("block2d seed 0 [")
