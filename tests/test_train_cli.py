"""`es-impedance train` and es_impedance.learn.train: smoke runs on both tasks, logs,
saved policies, resume == uninterrupted run, crash recovery, mismatched runs refused."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import LOG_FIELDS, read_log, read_state, train

TIMING = ("wall_s", "elapsed_s")


def strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_cli_smoke_block(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["train", "block2d", "--seed", "1", "--iterations", "3", "--out", str(out)])
    assert rc == 0
    captured = capsys.readouterr()
    assert "3/3" in captured.err and "success" in captured.err  # the progress bar
    assert "final mean return" in captured.out
    for name in ("run.json", "log.csv", "log.jsonl", "state.safetensors", "best.safetensors",
                 "final.safetensors", "summary.json"):
        assert (out / name).exists(), name
    rows = read_log(out)
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    with open(out / "log.csv") as f:
        table = list(csv.reader(f))
    assert tuple(table[0]) == LOG_FIELDS and len(table) == 4
    assert float(table[2][1]) == rows[1]["mean_return"]  # CSV keeps full precision
    final = es.load_policy(out / "final.safetensors")
    best = es.load_policy(out / "best.safetensors")
    assert final.num_params == best.num_params == 559
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 3 and summary["best_sample"]["return"] == pytest.approx(rows[-1]["best_return"])
    state = read_state(out)
    assert state["iteration"] == 3 and "rng_state" in state["cem"] and not (out / "state.json").exists()
    assert not list(out.glob("*.pkl")) and not list(out.glob("*.pickle"))


@pytest.mark.slow
def test_cli_smoke_peg(tmp_path, capsys):
    out = tmp_path / "peg"
    rc = main(["train", "peg", "--iterations", "1", "--num-samples", "3", "--num-elites", "2", "--out", str(out),
               "--quiet", "--joint-noise", "0.01"])
    assert rc == 0
    assert capsys.readouterr().err == ""
    assert es.load_policy(out / "final.safetensors").num_params == 1236
    assert json.loads((out / "run.json").read_text())["config"]["task_kwargs"] == {"initial_joint_noise": 0.01}


def test_resume_equals_uninterrupted(tmp_path):
    full = train(tmp_path / "full", "block2d", seed=4, iterations=4)
    part = train(tmp_path / "part", "block2d", seed=4, iterations=4, stop_after=2)
    assert len(part.rows) == 2 and not (tmp_path / "part" / "final.safetensors").exists()
    rest = train(tmp_path / "part", "block2d", seed=4, iterations=4)
    assert rest.resumed_from == 2
    assert strip(read_log(tmp_path / "part")) == strip(read_log(tmp_path / "full"))
    assert np.array_equal(rest.final_params, full.final_params)
    assert np.array_equal(rest.best_params, full.best_params)
    assert rest.final_evaluation == full.final_evaluation
    # extending a finished run continues from its state
    more = train(tmp_path / "part", "block2d", seed=4, iterations=5)
    assert more.resumed_from == 4 and [r["iteration"] for r in read_log(tmp_path / "part")] == [0, 1, 2, 3, 4]


def test_resume_drops_rows_written_after_the_last_state(tmp_path):
    ref = train(tmp_path / "ref", "block2d", seed=5, iterations=3)
    out = tmp_path / "crash"
    train(out, "block2d", seed=5, iterations=3, stop_after=2)
    with open(out / "log.jsonl", "a") as f:  # a run killed after logging iteration 2, before saving state
        f.write(json.dumps({**read_log(out)[-1], "iteration": 2, "mean_return": 0.0}) + "\n")
    train(out, "block2d", seed=5, iterations=3)
    assert strip(read_log(out)) == strip(ref.rows)
    assert len(list(csv.reader(open(out / "log.csv")))) == 4


def test_different_run_in_same_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    train(out, "block2d", seed=0, iterations=1)
    with pytest.raises(InvalidInputError, match="different run"):
        train(out, "block2d", seed=1, iterations=1)
    rc = main(["train", "block2d", "--seed", "0", "--init-std", "0.3", "--iterations", "1", "--out", str(out)])
    assert rc == 2 and "different run" in capsys.readouterr().err


def test_damaged_state_is_refused(tmp_path):
    out = tmp_path / "run"
    train(out, "block2d", seed=0, iterations=2, stop_after=1)
    data = bytearray((out / "state.safetensors").read_bytes())
    data[-3] ^= 0xFF  # one flipped bit pattern in the last tensor's bytes
    (out / "state.safetensors").write_bytes(bytes(data))
    with pytest.raises(InvalidInputError, match="damaged"):
        train(out, "block2d", seed=0, iterations=2)


def test_cli_bad_inputs(tmp_path, capsys):
    assert main(["train", "peg", "--start", "right", "--iterations", "1", "--out", str(tmp_path / "a")]) == 2
    assert "--start" in capsys.readouterr().err
    assert main(["train", "block2d", "--iterations", "0", "--out", str(tmp_path / "b")]) == 2
    assert "iterations" in capsys.readouterr().err
    assert main(["train", "block2d", "--iterations", "1", "--num-elites", "20", "--out", str(tmp_path / "c")]) == 2
    assert "num_elites" in capsys.readouterr().err
    assert main(["train", "block2d", "--iterations", "1", "--workers", "2", "--out", str(tmp_path / "d")]) == 2
    with pytest.raises(SystemExit):
        main(["train", "cartpole", "--out", str(tmp_path / "e")])
    with pytest.raises(InvalidInputError, match="task_kwargs"):
        train(tmp_path / "f", "block2d", iterations=1, task_kwargs={"initial_joint_noise": 0.1})


def test_named_start_option(tmp_path):
    res = train(tmp_path / "right", "block2d", seed=0, iterations=1, task_kwargs={"start": "right"})
    other = train(tmp_path / "default", "block2d", seed=0, iterations=1)
    assert res.rows[0]["mean_policy_return"] != other.rows[0]["mean_policy_return"]


def test_command_train_arguments_are_the_commands_defaults():
    """What examples/demo.py trains: the command's resolution of its defaults (the task's
    robust settings; the paper's with --paper), options refused with a ValueError naming
    them, never an argparse exit of the caller's process."""
    from es_impedance.learn.cli_train import command_train_arguments
    from es_impedance.learn.tasks import task_spec

    spec = task_spec("block2d")
    kw = command_train_arguments("block2d")
    assert kw["starts"] == spec.robust_starts and kw["task_kwargs"] == {spec.noise_field: spec.robust_noise}
    assert kw["validation"] == spec.robust_validation and kw["optimizer"].min_std == spec.robust_min_std
    assert kw["optimizer"].iterations == 100 and kw["optimizer"].init_std == spec.default_init_std
    paper = command_train_arguments("block2d", ["--paper", "--iterations", 7])
    assert (paper["starts"], paper["task_kwargs"], paper["validation"], paper["optimizer"].min_std,
            paper["optimizer"].iterations) == (1, {}, 0, 0.0, 7)
    for bad, word in ((["--bogus"], "--bogus"), (["--starts", "x"], "--starts"), (["--starts", "0"], "--starts"),
                      (["--seed", "1"], "--seed"), (["--out=x"], "--out"), (["--restarts", "2"], "--restarts"),
                      (["--iteration", "4"], "--iteration")):
        with pytest.raises(ValueError, match=word):
            command_train_arguments("block2d", bad)
    with pytest.raises(ValueError, match="invalid choice: 'nope'"):
        command_train_arguments("nope")
