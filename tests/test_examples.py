"""The examples run headless end to end (short versions) and write their plots."""

import importlib.util
import os

import pytest

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples")


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXAMPLES, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_demo_trains_certifies_and_plots(tmp_path):
    demo = _load("demo")
    assert demo.main(["--out", str(tmp_path), "--iterations", "3"]) == 0
    for f in ("demo.png", "demo.mp4", "certificate.json", "run/final.safetensors", "run/log.csv"):
        assert (tmp_path / f).stat().st_size > 0, f


@pytest.mark.slow
@pytest.mark.parametrize("rate", ["1000"])
def test_yumi_reach_example(tmp_path, rate):
    ex = _load("sim_yumi_reach")
    assert ex.main(["--out", str(tmp_path), "--duration", "1.0", "--rate", rate]) == 0
    assert (tmp_path / "yumi_reach.png").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda"])
def test_sim_reach_example_on_other_robots(tmp_path, robot):
    ex = _load("sim_reach")
    assert ex.main(["--robot", robot, "--out", str(tmp_path), "--duration", "1.0"]) == 0
    assert (tmp_path / f"{robot}_reach.png").stat().st_size > 0


def test_yumi_track_example(tmp_path, capsys):
    ex = _load("sim_yumi_track")
    assert ex.main(["--out", str(tmp_path), "--turns", "0.2", "--after-jump", "0.5", "--no-error-estimate"]) == 0
    assert (tmp_path / "yumi_track.png").stat().st_size > 0
    out = capsys.readouterr().out
    assert "with tank" in out and "without tank" in out and "holds" in out and "BROKEN" in out
