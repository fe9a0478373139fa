"""The optimiser registry: train calls the Optimizer protocol, CEM is its first entry, and an
optimiser added by ONE module (tests/plugins/optimizer_random_search.py) trains from the
CLI (``--optimizer random_search``, in-process and through ``ES_IMPEDANCE_PLUGINS``) and
resumes bit for bit; older runs (a run.json and a state that name no optimiser) resume as
CEM runs; run.json's missing fields are read with TrainConfig's own defaults."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEM, CEMConfig, make_policy, read_log, read_state, train
from es_impedance.learn.optimizers import (Optimizer, OptimizerSpec, optimizer_names, optimizer_spec,
                                           register_optimizer, spec_for_settings, unregister_optimizer)
from es_impedance.learn.run_config import TrainConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = os.path.join(ROOT, "tests")
PLUGIN = "plugins.optimizer_random_search"
FAST = {"horizon": 20}
TIMING = ("wall_s", "elapsed_s")


@pytest.fixture
def random_search():
    """The plugin optimiser, registered for the test and removed after it."""
    module = importlib.import_module(PLUGIN)
    register_optimizer(module.SPEC, replace=True)
    yield module
    unregister_optimizer(module.NAME)


def strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_cem_is_the_registered_default_and_follows_the_protocol(capsys):
    assert optimizer_names()[0] == "cem" and optimizer_spec("cem").optimizer is CEM
    cem = CEM(np.zeros(3), CEMConfig(num_samples=4, num_elites=2), 0)
    assert isinstance(cem, Optimizer) and spec_for_settings(cem.config).name == "cem"
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--optimizer {" + ",".join(optimizer_names()) + "}" in text and "(default: cem)" in text
    with pytest.raises(InvalidInputError, match="optimizer: expected one of 'cem', 'cma'"):
        train(None, "block2d", optimizer="nes")
    with pytest.raises(InvalidInputError, match="settings of a registered optimizer"):
        train(None, "block2d", optimizer={"num_samples": 4})


def test_registration_refuses_an_incomplete_or_second_optimizer():
    class NoTell:  # broken fixture: no tell()
        def ask(self, accept=None): ...
        def spread(self): ...
        def state(self): ...
        @classmethod
        def from_state(cls, arrays, meta): ...

    with pytest.raises(InvalidInputError, match="tell"):
        OptimizerSpec("notell", NoTell, CEMConfig, lambda task, robust=False: CEMConfig())
    with pytest.raises(InvalidInputError, match="already registered"):
        register_optimizer(optimizer_spec("cem"))
    with pytest.raises(InvalidInputError, match="already registered"):  # the same settings class under another name
        register_optimizer(OptimizerSpec("cem2", CEM, CEMConfig, lambda task, robust=False: CEMConfig()))
    assert "cem2" not in optimizer_names()


def test_frozen_entries_stay_frozen_under_a_std_floor():
    frozen = np.array([True, False, True])
    cem = CEM(np.ones(3), CEMConfig(num_samples=6, num_elites=3, min_std=0.5), 0, frozen=frozen)
    for _ in range(3):
        thetas, _, _ = cem.ask()
        assert np.all(thetas[:, frozen] == 1.0)
        cem.tell(thetas, -np.abs(thetas).sum(axis=1))
        assert np.all(cem.std[frozen] == 0.0) and np.all(cem.std[~frozen] >= 0.5)


# ---------------------------------------------------------------------- an optimiser in one module
def test_an_optimizer_from_one_module_trains_from_the_cli_and_resumes_bit_for_bit(random_search, tmp_path, capsys):
    argv = ["train", "block2d", "--optimizer", random_search.NAME, "--paper", "--iterations", "3",
            "--num-samples", "4", "--shrink", "0.5", "--quiet", "--threads", "1"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([*argv, "--out", str(full)]) == 0
    config = json.loads((full / "run.json").read_text())["config"]
    assert config["optimizer"] == random_search.NAME and "cem" not in config
    settings = config[random_search.NAME]
    assert settings["shrink"] == 0.5 and settings["num_samples"] == 4 and settings["init_std"] == 0.25
    state = read_state(full)
    assert state["optimizer"] == random_search.NAME and state[random_search.NAME]["iteration"] == 3
    rows = read_log(full)
    assert [r["cem_std_mean"] for r in rows][0] in (0.25, 0.125)  # the plugin's spread(): its step
    assert not np.array_equal(es.load_policy(full / "final.safetensors").get_params(), make_policy("block2d").get_params())
    # interrupted after one iteration (through the API), resumed by the CLI command: the same bits
    train(part, "block2d", 0, 3, optimizer=random_search.RandomSearchConfig(num_samples=4, shrink=0.5, init_std=0.25),
          stop_after=1)
    assert main([*argv, "--out", str(part)]) == 0
    assert "resumed" in capsys.readouterr().out
    for name in ("final.safetensors", "best.safetensors"):
        assert (part / name).read_bytes() == (full / name).read_bytes(), name
    assert strip(read_log(part)) == strip(rows)
    # a CEM setting is refused for the other optimiser, and a CEM run cannot resume as another optimiser
    assert main([*argv, "--num-elites", "2", "--out", str(tmp_path / "bad")]) == 2
    assert "--num-elites: a setting of the cem optimizer" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    cem_run = tmp_path / "cem"
    train(cem_run, "block2d", 0, 2, task_kwargs=FAST, stop_after=1)
    with pytest.raises(InvalidInputError, match=r"different run \(differs in \['cem', 'optimizer', 'random_search'\]"):
        train(cem_run, "block2d", 0, 2, task_kwargs=FAST, optimizer=random_search.NAME)


def test_the_command_line_loads_optimizer_plugins_from_the_environment(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, TESTS, os.environ.get("PYTHONPATH", "")]),
           "ES_IMPEDANCE_PLUGINS": PLUGIN}
    r = subprocess.run([sys.executable, "-m", "es_impedance.cli", "train", "block2d", "--optimizer", "random_search",
                        "--paper", "--iterations", "2", "--num-samples", "3", "--quiet", "--threads", "1",
                        "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["optimizer"] == "random_search"


# ---------------------------------------------------------------------- older runs
def _edit_state(out, edit) -> None:
    """Rewrite the state file's JSON document with ``edit(doc)`` (its tensors kept)."""
    from safetensors.numpy import load, save

    from es_impedance.learn.run_dir import STATE_METADATA_KEY

    data = (out / "state.safetensors").read_bytes()
    header = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])
    doc = json.loads(header["__metadata__"][STATE_METADATA_KEY])
    edit(doc)
    (out / "state.safetensors").write_bytes(save(load(data), metadata={STATE_METADATA_KEY: json.dumps(doc)}))


def _without_the_optimizer_name(doc) -> None:
    """The state as written before the registry: the CEM's state under "cem" only."""
    assert doc.pop("optimizer") == "cem"


def test_a_run_written_before_the_registry_and_its_later_fields_resumes(tmp_path):
    ref = train(tmp_path / "ref", "block2d", seed=6, iterations=3, task_kwargs=FAST)
    old = tmp_path / "old"
    train(old, "block2d", seed=6, iterations=3, task_kwargs=FAST, stop_after=2)
    doc = json.loads((old / "run.json").read_text())
    identity = {"task", "seed", "cem", "task_kwargs", "policy_kwargs"}
    doc["config"] = {k: v for k, v in doc["config"].items() if k in identity}  # no optimizer, starts, validation, ...
    (old / "run.json").write_text(json.dumps(doc))
    _edit_state(old, _without_the_optimizer_name)
    res = train(old, "block2d", seed=6, iterations=3, task_kwargs=FAST)
    assert res.resumed_from == 2 and np.array_equal(res.final_params, ref.final_params)
    assert strip(read_log(old)) == strip(ref.rows)
    assert (old / "final.safetensors").read_bytes() == (tmp_path / "ref" / "final.safetensors").read_bytes()


def test_missing_fields_are_read_with_the_dataclass_defaults():
    defaults = TrainConfig.defaults()
    plain = TrainConfig()
    assert defaults["optimizer"] == "cem" and "task" not in defaults and "seed" not in defaults
    for name, value in defaults.items():
        if name != "optimizer":
            assert json.loads(json.dumps(getattr(plain, name))) == value, name
    assert TrainConfig.from_dict({"task": "block2d", "seed": 0, "cem": CEMConfig().to_dict()}) == plain


def test_a_state_of_an_unknown_optimizer_is_refused_as_damaged(tmp_path, random_search):
    out = tmp_path / "run"
    train(out, "block2d", 0, 2, task_kwargs=FAST, optimizer=random_search.NAME, stop_after=1)
    unregister_optimizer(random_search.NAME)
    with pytest.raises(InvalidInputError, match="optimizer: expected one of"):
        train(out, "block2d", 0, 2, task_kwargs=FAST, optimizer=random_search.NAME)
    register_optimizer(random_search.SPEC)
    _edit_state(out, lambda doc: doc.update(optimizer="nes"))  # a name no module registered
    with pytest.raises(InvalidInputError, match="damaged"):
        train(out, "block2d", 0, 2, task_kwargs=FAST, optimizer=random_search.NAME)
