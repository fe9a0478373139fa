"""Warm starts (``train(..., init_from=POLICY)``, ``es-impedance train --init-from``): the
initial CEM mean is a policy file's parameters; the run keeps a copy and its SHA-256, and a
resume with another file (or none) is refused, never silently continued."""

from __future__ import annotations

import json

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEMConfig, train
from es_impedance.learn.tasks import make_policy

TASK = {"horizon": 30}
CEM_SMALL = CEMConfig(num_samples=4, num_elites=2, init_std=0.1, iterations=3)


@pytest.fixture
def warm(tmp_path):
    pol = make_policy("block2d", 11)  # another seed's initialisation: not what seed 0 would draw
    path = tmp_path / "warm.safetensors"
    es.save_policy(pol, path)
    return path, pol.get_params()


def test_the_warm_start_is_the_initial_mean(tmp_path, warm):
    path, theta = warm
    out = tmp_path / "run"
    res = train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_from=path)
    ref = train(None, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_mean=theta)
    cold = train(None, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK)
    assert np.array_equal(res.final_params, ref.final_params)
    assert not np.array_equal(res.final_params, cold.final_params)  # the warm start did change the run
    assert (out / "init.safetensors").read_bytes() == path.read_bytes()
    import hashlib

    cfg = json.loads((out / "run.json").read_text())["config"]
    assert cfg["init_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_resume_needs_the_same_file(tmp_path, warm):
    path, _ = warm
    out = tmp_path / "run"
    train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_from=path, stop_after=1)
    other = tmp_path / "other.safetensors"
    es.save_policy(make_policy("block2d", 12), other)
    for kwargs in ({"init_from": other}, {}):
        with pytest.raises(InvalidInputError, match="different run"):
            train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, **kwargs)
    res = train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_from=path)
    assert res.resumed_from == 1


def test_a_file_of_another_architecture_is_refused_before_anything_is_written(tmp_path, capsys):
    peg_policy = tmp_path / "peg.safetensors"
    es.save_policy(make_policy("peg", 0), peg_policy)
    out = tmp_path / "run"
    with pytest.raises(InvalidInputError, match="architecture"):
        train(out, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_from=peg_policy)
    assert not out.exists()
    assert main(["train", "block2d", "--out", str(out), "--init-from", str(peg_policy), "--iterations", "1"]) == 2
    assert "init_from" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="does not exist|No such|missing"):
        train(out, "block2d", 0, init_from=tmp_path / "missing.safetensors")
    block_policy = tmp_path / "block.safetensors"
    es.save_policy(make_policy("block2d", 3), block_policy)
    with pytest.raises(InvalidInputError, match="not both"):
        train(None, "block2d", 0, cem=CEM_SMALL, task_kwargs=TASK, init_from=block_policy, init_mean=np.zeros(559))


def test_cli_init_from(tmp_path, warm, capsys):
    path, _ = warm
    out = tmp_path / "run"
    argv = ["train", "block2d", "--out", str(out), "--iterations", "2", "--num-samples", "4", "--num-elites", "2",
            "--quiet", "--paper", "--init-from", str(path)]
    assert main(argv) == 0
    assert (out / "init.safetensors").exists()
    assert main(argv) == 0  # the same command resumes (here: the finished run is kept)
