"""CMA-ES, the second optimiser of the registry (es_impedance.learn.optimizers.cma_es): it
trains block2d from the CLI (``--optimizer cma``), a run interrupted and resumed by the same
command equals an uninterrupted one byte for byte (policies, logs, the state's optimiser
section and arrays), frozen entries never move, bad settings and other settings on resume are
refused naming the setting, and a state that does not replay is refused as damaged."""

from __future__ import annotations

import json

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import make_policy, read_log, read_state, train
from es_impedance.learn.optimizers import Optimizer, optimizer_spec, spec_for_settings
from es_impedance.learn.optimizers.cma_es import CMAES, CMAESConfig, default_population

FAST = {"horizon": 20}
TIMING = ("wall_s", "elapsed_s")


def strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def state_arrays(out):
    from safetensors.numpy import load

    return load((out / "state.safetensors").read_bytes())


def sphere(thetas):
    """A score to maximise: minus the squared distance to 1."""
    return -((thetas - 1.0) ** 2).sum(axis=1)


def reject_positive_first(thetas):
    """An accept screen that rejects about half of the candidates (exercises the redraws)."""
    return thetas[:, 0] < thetas[:, 1]


def run(opt, iterations, accept=None):
    for _ in range(iterations):
        thetas, _, _ = opt.ask(accept)
        opt.tell(thetas, sphere(thetas))
    return opt


# ---------------------------------------------------------------------- the optimiser
def test_cma_is_registered_with_the_protocol_and_the_default_population():
    spec = optimizer_spec("cma")
    assert spec.optimizer is CMAES and spec.settings is CMAESConfig
    opt = CMAES(np.zeros(559), CMAESConfig(), 0)
    assert isinstance(opt, Optimizer) and spec_for_settings(opt.config).name == "cma"
    assert opt.population == default_population(559) == 22 and default_population(1236) == 25
    assert opt.es.opts["CMA_diagonal"] is True
    thetas, redraws, still = opt.ask()
    assert thetas.shape == (22, 559) and (redraws, still) == (0, 0)
    assert np.allclose(thetas.std(axis=0).mean(), 0.25, rtol=0.1)  # sigma_0 = 0.25
    with pytest.raises(InvalidInputError, match="thetas: expected the 22 candidates of the last ask"):
        opt.tell(thetas + 1e-9, sphere(thetas))  # the state replays the asked candidates: no others
    used = opt.tell(thetas, sphere(thetas))
    with pytest.raises(InvalidInputError, match="tell\\(\\) without a preceding ask"):
        opt.tell(thetas, sphere(thetas))
    assert list(used) == list(np.argsort(-sphere(thetas), kind="stable")[:11]) and opt.iteration == 1
    # maximising: a few iterations move the mean towards the optimum of the score
    start = -((opt.mean - 1) ** 2).sum()
    run(opt, 30)
    assert -((opt.mean - 1) ** 2).sum() > start
    full = CMAES(np.zeros(12), CMAESConfig(full_covariance=True), 3)
    assert full.es.opts["CMA_diagonal"] is False and full.population == default_population(12)


@pytest.mark.parametrize("full", [False, True])
def test_a_resumed_optimizer_continues_exactly_with_redraws(full):
    config = CMAESConfig(sigma=0.3, full_covariance=full, max_redraws=50)
    ref = run(CMAES(np.zeros(20), config, np.random.default_rng(7)), 6, reject_positive_first)
    part = run(CMAES(np.zeros(20), config, np.random.default_rng(7)), 2, reject_positive_first)
    arrays, meta = part.state()
    assert any(h["redrawn"] for h in meta["history"])  # the screen did redraw
    meta = json.loads(json.dumps(meta, allow_nan=False))  # as saved: JSON
    resumed = run(CMAES.from_state(arrays, meta), 4, reject_positive_first)
    assert np.array_equal(resumed.mean, ref.mean) and resumed.sigma == ref.sigma
    assert np.array_equal(resumed.es.stds, ref.es.stds)
    ref_arrays, ref_meta = ref.state()
    got_arrays, got_meta = resumed.state()
    assert got_meta == ref_meta
    assert all(np.array_equal(got_arrays[k], ref_arrays[k]) for k in ref_arrays)


def test_a_state_that_does_not_replay_is_refused():
    opt = run(CMAES(np.zeros(10), CMAESConfig(), 1), 3)
    arrays, meta = opt.state()
    forged = json.loads(json.dumps(meta))
    forged["history"][1]["scores"] = [-s for s in forged["history"][1]["scores"]]  # the reverse ranking
    with pytest.raises(InvalidInputError, match="does not reproduce the saved mean"):
        CMAES.from_state(arrays, forged)
    with pytest.raises(InvalidInputError, match="does not reproduce"):
        CMAES.from_state({**arrays, "cma_mean": arrays["cma_mean"] + 1e-12}, meta)
    forged = json.loads(json.dumps(meta))
    forged["history"][0]["redrawn"] = [99]
    with pytest.raises(InvalidInputError, match=r"history entry 0 does not replay \(redrawn"):
        CMAES.from_state(arrays, forged)
    forged = json.loads(json.dumps(meta))
    forged["iteration"] = 2
    with pytest.raises(InvalidInputError, match="iteration: expected the number of history entries"):
        CMAES.from_state(arrays, forged)
    with pytest.raises(InvalidInputError, match="malformed"):
        CMAES.from_state({"cma_mean0": arrays["cma_mean0"]}, meta)


def test_frozen_entries_never_move():
    frozen = np.zeros(15, dtype=bool)
    frozen[[0, 4, 9, 14]] = True
    mean0 = np.linspace(-1, 1, 15)
    opt = CMAES(mean0, CMAESConfig(sigma=0.5), 2, frozen=frozen)
    assert opt.population == default_population(11)  # lambda of the 11 free entries
    for _ in range(5):
        thetas, _, _ = opt.ask(reject_positive_first)
        assert np.all(thetas[:, frozen] == mean0[frozen]) and np.all(thetas[:, ~frozen] != mean0[~frozen])
        opt.tell(thetas, sphere(thetas))
        assert np.all(opt.mean[frozen] == mean0[frozen])
    assert np.all(np.abs(opt.mean[~frozen] - mean0[~frozen]) > 0)
    resumed = CMAES.from_state(*opt.state())  # the mask is part of the state
    assert np.array_equal(resumed.frozen, frozen)
    thetas, _, _ = resumed.ask()
    assert np.all(thetas[:, frozen] == mean0[frozen])
    # through train (in memory): the final mean keeps the frozen parameters
    init = make_policy("block2d").get_params()
    mask = np.zeros(init.shape, dtype=bool)
    mask[::2] = True
    res = train(None, "block2d", 0, 2, optimizer=CMAESConfig(population=6, iterations=2), task_kwargs=FAST,
                frozen=mask)
    assert np.array_equal(res.final_params[mask], init[mask]) and not np.array_equal(res.final_params, init)
    with pytest.raises(InvalidInputError, match="frozen: expected at least 2 free entries"):
        CMAES(np.zeros(3), CMAESConfig(), 0, frozen=np.array([True, True, False]))


@pytest.mark.parametrize("settings, match", [
    ({"sigma": 0.0}, "sigma: expected a finite number > 0, got 0.0"),
    ({"sigma": float("nan")}, "sigma: expected a finite number > 0"),
    ({"sigma": True}, "sigma: expected a finite number > 0"),
    ({"population": 3}, r"population: expected an integer >= 4 or None .*, got 3"),
    ({"population": 6.0}, "population: expected an integer >= 4"),
    ({"full_covariance": "yes"}, "full_covariance: expected a bool, got 'yes'"),
    ({"iterations": 0}, "iterations: expected a positive integer, got 0"),
    ({"max_redraws": -1}, "max_redraws: expected an integer >= 0, got -1"),
    ({"reject_initial_action": 1}, "reject_initial_action: expected a bool"),
])
def test_bad_settings_are_refused_naming_the_setting(settings, match):
    with pytest.raises(InvalidInputError, match=match):
        CMAESConfig(**settings)


def test_the_cli_refuses_bad_settings_and_other_optimizers_settings(tmp_path, capsys):
    base = ["train", "block2d", "--optimizer", "cma", "--paper", "--iterations", "1", "--quiet", "--threads", "1"]
    assert main([*base, "--cma-population", "2", "--out", str(tmp_path / "a")]) == 2
    assert "population: expected an integer >= 4" in capsys.readouterr().err
    assert main([*base, "--cma-sigma", "-1", "--out", str(tmp_path / "b")]) == 2
    assert "sigma: expected a finite number > 0, got -1.0" in capsys.readouterr().err
    assert main([*base, "--num-elites", "2", "--out", str(tmp_path / "c")]) == 2
    assert "--num-elites: a setting of the cem optimizer, not of cma" in capsys.readouterr().err
    assert main(["train", "block2d", "--cma-full", "--paper", "--iterations", "1", "--quiet",
                 "--out", str(tmp_path / "d")]) == 2
    assert "--cma-full: a setting of the cma optimizer, not of cem" in capsys.readouterr().err
    assert not any((tmp_path / d).exists() for d in "abcd")


# ---------------------------------------------------------------------- through the CLI
def test_cma_trains_block2d_from_the_cli_and_resumes_byte_for_byte(tmp_path, capsys):
    common = ["train", "block2d", "--optimizer", "cma", "--paper", "--cma-population", "6", "--quiet", "--threads", "1"]
    argv = [*common, "--iterations", "4", "--cma-sigma", "0.3"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*argv, "--out", str(full)]) == 0
    config = json.loads((full / "run.json").read_text())["config"]
    assert config["optimizer"] == "cma" and "cem" not in config
    assert config["cma"] == {"sigma": 0.3, "population": 6, "full_covariance": False, "iterations": 4,
                             "reject_initial_action": True, "max_redraws": 1000}
    state = read_state(full)
    assert state["optimizer"] == "cma" and state["cma"]["iteration"] == 4 and state["cma"]["population"] == 6
    assert len(state["cma"]["history"]) == 4 and all(len(h["scores"]) == 6 for h in state["cma"]["history"])
    rows = read_log(full)
    assert len(rows) == 4 and 0 < rows[0]["cem_std_mean"] < 0.35  # spread(): the mean std sigma D sqrt(diag C)
    final = es.load_policy(full / "final.safetensors").get_params()
    assert not np.array_equal(final, make_policy("block2d").get_params())
    assert np.array_equal(final, state_arrays(full)["cma_mean"])
    # interrupted after 2 iterations (through the API), resumed by the same CLI command
    train(part, "block2d", 0, 4, optimizer=CMAESConfig(sigma=0.3, population=6, iterations=4), stop_after=2)
    assert read_state(part)["cma"]["iteration"] == 2
    assert main([*argv, "--out", str(part)]) == 0
    assert "resumed" in capsys.readouterr().out
    for name in ("final.safetensors", "best.safetensors"):
        assert (part / name).read_bytes() == (full / name).read_bytes(), name
    assert strip(read_log(part)) == strip(rows)
    got, want = read_state(part), read_state(full)
    assert got["cma"] == want["cma"] and got["best"] == want["best"] and got["sha256"] == want["sha256"]
    a, b = state_arrays(part), state_arrays(full)
    assert set(a) == set(b) and all(a[k].tobytes() == b[k].tobytes() for k in a)
    # resuming with other settings, or as another optimiser, is refused and changes nothing
    before = (part / "state.safetensors").read_bytes()
    assert main([*common, "--cma-sigma", "0.5", "--iterations", "5", "--out", str(part)]) == 2
    assert "different run (differs in ['cma']" in capsys.readouterr().err
    assert main([*common, "--cma-full", "--cma-sigma", "0.3", "--iterations", "5", "--out", str(part)]) == 2
    assert "different run (differs in ['cma']" in capsys.readouterr().err
    with pytest.raises(InvalidInputError, match=r"different run \(differs in \['cem', 'cma', 'optimizer'\]"):
        train(part, "block2d", 0, 5, task_kwargs=None)
    assert (part / "state.safetensors").read_bytes() == before
