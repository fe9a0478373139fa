"""`es-impedance train` start distributions: robust defaults, named starts, --paper, and
summary.json with both checkpoints evaluated on fresh starts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from es_impedance.cli import main

SMALL = ["--iterations", "1", "--num-samples", "3", "--num-elites", "2", "--quiet"]


def run_json(out):
    return json.loads((out / "run.json").read_text())["config"]


def test_robust_default_and_summary_with_both_checkpoints(tmp_path, capsys):
    out = tmp_path / "robust"
    assert main(["train", "block2d", "--out", str(out), *SMALL]) == 0
    cfg = run_json(out)
    assert cfg["starts"] == 5 and cfg["task_kwargs"] == {"start_noise": 0.05} and cfg["cem"]["min_std"] == 0.02
    assert cfg["validation"] == 20  # the block's CEM means are validated by default
    summary = json.loads((out / "summary.json").read_text())
    assert summary["deliverable"].startswith("validated.safetensors")
    for key in ("final_mean", "best_sample", "validated_mean"):
        fresh = summary[key]["fresh_starts"]
        assert fresh["n"] == 20 and 0.0 <= fresh["success_rate"] <= 1.0
    assert "fresh starts" in capsys.readouterr().out


@pytest.mark.slow
def test_peg_robust_default(tmp_path):
    out = tmp_path / "peg"
    assert main(["train", "peg", "--out", str(out), *SMALL]) == 0
    cfg = run_json(out)
    assert cfg["starts"] == 4 and cfg["task_kwargs"] == {"initial_joint_noise": 0.1} and cfg["cem"]["min_std"] == 0.05
    # validated every 5th iteration in both holes: ours and the paper's physical one
    assert cfg["validation"] == 20 and cfg["validation_every"] == 5
    assert [sc.get("hole_shape", "square") for sc in cfg["validation_scenes"]] == ["square", "round"]
    assert all(sc["initial_joint_noise"] == 0.1 for sc in cfg["validation_scenes"])


def test_named_starts_and_paper_setting(tmp_path):
    named = tmp_path / "named"
    assert main(["train", "block2d", "--out", str(named), "--start", "default,upper_left,right",
                 "--start-noise", "0", *SMALL]) == 0
    cfg = run_json(named)
    # no noise: each named start once (a repeated exact start would score the same episode again)
    assert cfg["starts"] == 3 and cfg["task_kwargs"] == {"start": "default,upper_left,right"}
    summary = json.loads((named / "summary.json").read_text())
    assert summary["final_mean"]["fresh_starts"]["n"] == 3  # no noise: the three named starts
    paper = tmp_path / "paper"
    assert main(["train", "peg", "--paper", "--out", str(paper), *SMALL]) == 0
    cfg = run_json(paper)
    assert cfg["starts"] == 1 and cfg["task_kwargs"] == {} and cfg["cem"]["min_std"] == 0.0 and cfg["validation"] == 0


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_exact_named_starts_once_each_give_the_same_cem_as_repeated(noise):
    """Why the CLI trains exact named starts with K = n: K = 2n repeats each exact start and
    scores the same episodes again, so the CEM (elites, means, stds) is identical. With noise
    (the broken case for that claim) the 2n starts are different draws and the runs differ."""
    from es_impedance.learn import CEMConfig, train

    cem = CEMConfig(num_samples=4, num_elites=2, init_std=0.25, iterations=2, min_std=0.02)
    kw = {"start": "default,upper_left,right", "start_noise": noise}
    once, twice = (train(None, "block2d", 0, cem=cem, task_kwargs=kw, starts=k, threads=1) for k in (3, 6))
    scores = [np.array([[r[k] for k in ("max_return", "min_return", "mean_policy_return")] for r in res.rows])
              for res in (once, twice)]
    same_scores = np.allclose(*scores, rtol=1e-12, atol=0.0)
    assert same_scores == (noise == 0.0)
    if noise == 0.0:
        np.testing.assert_array_equal(once.final_params, twice.final_params)


@pytest.mark.parametrize("extra, message", [
    (["--paper", "--starts", "3"], "--paper"),
    (["--paper", "--start", "default,right"], "--paper"),
    (["--starts", "0"], "--starts"),
    (["--start-noise", "-1"], "--start-noise"),
])
def test_bad_start_settings_are_refused(tmp_path, capsys, extra, message):
    out = tmp_path / "bad"
    assert main(["train", "block2d", "--out", str(out), *SMALL, *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (out / "run.json").exists()


def test_peg_hole_choice_trains_and_evaluates_in_the_physical_scene(tmp_path, capsys):
    """--hole physical trains in the paper's physical hole (recorded in run.json, so a resume
    or an eval rebuilds that scene); eval --hole overrides the run's scene; the block refuses it."""
    from es_impedance import save_policy
    from es_impedance.envs.peg import PHYSICAL_HOLE, PegInHole
    from es_impedance.learn.evaluate import evaluate_run, load_run_policy, play_episode

    phys = tmp_path / "phys"
    assert main(["train", "peg", "--paper", "--hole", "physical", "--out", str(phys), *SMALL]) == 0
    assert run_json(phys)["task_kwargs"] == PHYSICAL_HOLE
    sim = tmp_path / "sim"
    assert main(["train", "peg", "--paper", "--out", str(sim), *SMALL]) == 0
    # a stiff policy (S at its upper clamp) that drives the peg into the hole's rim and walls
    _, policy, _ = load_run_policy(sim)
    theta = policy.get_params()
    eta = policy.layout["eta"]
    theta[eta.offset:eta.offset + 3] = policy.eta_bounds[1]
    policy.set_params(theta)
    stiff = tmp_path / "stiff.safetensors"
    save_policy(policy, stiff)
    returns = {scene: play_episode(PegInHole(**kw), policy)[0].ret for scene, kw in (("sim", {}), ("physical", PHYSICAL_HOLE))}
    assert returns["sim"] != returns["physical"]
    assert evaluate_run(sim, checkpoint=str(stiff), starts=1)[0].episodes[0].ret == returns["sim"]
    assert evaluate_run(sim, checkpoint=str(stiff), starts=1, hole="physical")[0].episodes[0].ret == returns["physical"]
    assert evaluate_run(phys, checkpoint=str(stiff), starts=1)[0].episodes[0].ret == returns["physical"]
    assert evaluate_run(phys, checkpoint=str(stiff), starts=1, hole="sim")[0].episodes[0].ret == returns["sim"]
    capsys.readouterr()
    assert main(["train", "block2d", "--hole", "physical", "--out", str(tmp_path / "b"), *SMALL]) == 2
    assert "--hole: only the peg task" in capsys.readouterr().err
    with pytest.raises(Exception, match="hole"):
        evaluate_run(sim, starts=1, hole="round")
