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


# the same small task with every mean validated on the three named starts (no start noise)
VAL_KW = {**KW, "validation": 3}


def _best_validated(rows):
    return max((r["validation_success_rate"], r["validation_return"]) for r in rows
               if r["validation_success_rate"] is not None)


def test_screening_by_validation_picks_the_best_validated_mean(tmp_path):
    seeds = [SEED + RESTART_SEED_STRIDE * r for r in range(3)]
    plain = [train(None, "block2d", s, 2, **VAL_KW) for s in seeds]
    expected = [_best_validated(p.rows[:2]) for p in plain]
    run = train_with_restarts(tmp_path / "v", "block2d", SEED, restarts=3, screen_iterations=2, iterations=3,
                              screen_by="validation", **VAL_KW)
    assert run.record.screen_by == "validation"
    got = [(c.screen_success_rate, c.screen_score) for c in run.record.candidates]
    assert got == [pytest.approx(e, rel=1e-12) for e in expected]
    best = max(range(3), key=lambda r: (*expected[r], -r))
    assert run.record.chosen == best
    # here the best-return screening would choose another candidate
    assert best != int(np.argmax([max(r["best_return"] for r in p.rows[:2]) for p in plain]))
    # the chosen line is the chosen seed's uninterrupted run
    full = train(None, "block2d", seeds[best], 3, **VAL_KW)
    np.testing.assert_array_equal(run.result.final_params, full.final_params)
    assert RestartsRecord.from_dict(json.loads((tmp_path / "v" / RESTARTS_FILE).read_text())) == run.record
    # resuming with the other screening is refused
    with pytest.raises(InvalidInputError, match="screen_by=validation"):
        train_with_restarts(tmp_path / "v", "block2d", SEED, restarts=3, screen_iterations=2, iterations=3, **VAL_KW)


def test_screening_by_validation_needs_validation_and_a_known_key(tmp_path):
    with pytest.raises(InvalidInputError, match="validation >= 1"):
        train_with_restarts(tmp_path / "a", "block2d", restarts=2, screen_iterations=1, iterations=3,
                            screen_by="validation", **KW)
    with pytest.raises(InvalidInputError, match="screen_by"):
        train_with_restarts(tmp_path / "b", "block2d", restarts=2, screen_iterations=1, iterations=3,
                            screen_by="median", **VAL_KW)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_record_from_before_screen_by_reads_as_the_best_return():
    old = {"seed": 0, "restarts": 2, "screen_iterations": 1, "iterations": 3, "chosen": 1,
           "candidates": [{"index": 0, "seed": 0, "run": "candidates/r0", "screen_score": -5.0},
                          {"index": 1, "seed": 1000, "run": "candidates/r1", "screen_score": -4.0}]}
    record = RestartsRecord.from_dict(old)
    assert record.screen_by == "best_return"
    assert [c.screen_success_rate for c in record.candidates] == [None, None]
    assert [c.key() for c in record.candidates] == [(-5.0,), (-4.0,)]
    # screened by validation, the success rate ranks first, the return breaks ties
    from es_impedance.learn.restarts import CandidateScore

    more, fewer = CandidateScore(0, 0, "r0", -100.0, 0.5), CandidateScore(1, 1, "r1", -10.0, 0.4)
    assert more.key() > fewer.key() and CandidateScore(2, 2, "r2", -90.0, 0.5).key() > more.key()


def test_cli_screen_by_validation(tmp_path, capsys):
    from es_impedance.cli import main

    small = ["--num-samples", "4", "--num-elites", "2", "--quiet", "--start", "default,right", "--start-noise", "0"]
    out = tmp_path / "r"
    assert main(["train", "block2d", "--restarts", "2", "--screen-iterations", "1", "--iterations", "2",
                 "--screen-by", "validation", "--validation", "2", "--out", str(out), *small]) == 0
    text = capsys.readouterr().out
    assert "restarts: screening scores (best validated mean) after 1 iterations r0 " in text and " % (return " in text
    assert RestartsRecord.from_dict(json.loads((out / RESTARTS_FILE).read_text())).screen_by == "validation"
    assert main(["train", "block2d", "--restarts", "2", "--screen-iterations", "1", "--iterations", "2",
                 "--screen-by", "validation", "--validation", "0", "--out", str(tmp_path / "n"), *small]) == 2
    assert "--screen-by validation" in capsys.readouterr().err and not (tmp_path / "n").exists()
