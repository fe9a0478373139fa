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
def test_demo_trains_the_command_default_and_reports_fresh_starts(tmp_path, capsys):
    """The demo trains what ``es-impedance train block2d`` trains (the same run.json and the
    same policies), certifies the deliverable, and its report is what the deliverable does:
    every fresh and named outcome replayed through the gymnasium API, the printed rates
    those outcomes, and a failure in the video when there is one."""
    import json
    import re

    import numpy as np

    import es_impedance as es
    from es_impedance.cli import main
    from es_impedance.learn import make_task
    from es_impedance.learn.evaluate import play_episode

    demo = _load("demo")
    out = tmp_path / "demo"
    assert demo.main(["--out", str(out), "--iterations", "8", "--fresh", "12"]) == 0
    printed = capsys.readouterr().out
    for f in ("demo.png", "demo.mp4", "certificate.json", "report.json", "run/validated.safetensors", "run/log.csv"):
        assert (out / f).stat().st_size > 0, f
    # the command's run, byte for byte the same settings and policies
    assert main(["train", "block2d", "--iterations", "8", "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    capsys.readouterr()
    assert json.loads((out / "run/run.json").read_text())["config"] == \
        json.loads((tmp_path / "cli/run.json").read_text())["config"]
    for name in ("validated", "final"):
        np.testing.assert_array_equal(es.load_policy(out / f"run/{name}.safetensors").get_params(),
                                      es.load_policy(tmp_path / f"cli/{name}.safetensors").get_params())
    report = json.loads((out / "report.json").read_text())
    assert report["deliverable"] == "validated" and report["certificate_ok"]
    assert json.loads((out / "certificate.json").read_text())["ok"]
    # the fresh starts: the task's distribution with default_rng(777), replayed one by one
    env = make_task("block2d", {"start_noise": 0.05})
    starts = env.draw_starts(np.random.default_rng(777), 12)
    np.testing.assert_array_equal(np.array(report["fresh"]["starts"]), starts)
    policy = es.load_policy(out / "run/validated.safetensors")
    fresh_ok = [play_episode(env, policy, options={"start": s})[0].success for s in starts]
    named_ok = [play_episode(env, policy, options={"start": n})[0].success for n in ("default", "upper_left", "right")]
    assert report["fresh"]["success"] == fresh_ok and report["named"]["success"] == named_ok
    k = sum(fresh_ok)
    line = printed.strip().splitlines()[-1]
    assert re.search(rf"deliverable \(validated\.safetensors\) inserts from {100 * k / 12:.1f} % \({k}/12\) of 12 "
                     rf"fresh starts .* from {sum(named_ok)}/3 named starts", line), line
    filmed = [fresh_ok[i] for i in report["filmed_fresh"]]
    assert len(filmed) == min(4, 12)
    assert (False in filmed) == (False in fresh_ok) and (True in filmed) == (True in fresh_ok)


def test_demo_refuses_fresh_starts_that_training_drew(tmp_path, capsys):
    """Iteration k's starts are default_rng(SeedSequence([seed, k])): with --seed 777,
    default_rng(777) draws iteration 0's starts, and the demo refuses to call them fresh
    (exit 2, before it trains)."""
    from es_impedance.learn import make_task

    demo = _load("demo")
    env = make_task("block2d", {"start_noise": 0.05})
    assert demo.fresh_starts(env, 50, 777, 0, 20, 5, 20).shape == (50, 2)
    with pytest.raises(ValueError, match="training or validation drew"):
        demo.fresh_starts(env, 50, 777, 777, 20, 5, 20)
    assert demo.main(["--out", str(tmp_path), "--seed", "777", "--iterations", "2", "--no-video"]) == 2
    assert "5 of its 400 starts are starts the run's training or validation drew" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_demo_films_failures_first():
    import numpy as np

    demo = _load("demo")
    ok = np.array([True, True, False, True, True, False, False])
    assert demo.films_of(ok, 4) == [0, 1, 2, 5]
    assert demo.films_of(ok, 1) == [2]
    assert demo.films_of(np.ones(5, bool), 4) == [0, 1, 2, 3]
    assert demo.films_of(np.array([False, False, True]), 4) == [0, 1, 2]
    assert demo.films_of(ok, 0) == []


@pytest.mark.slow
def test_demo_exits_1_when_the_certificate_fails(tmp_path, monkeypatch, capsys):
    """A deliverable that violates convexity (tests/broken_policies.py) fails the real
    certificate, and the demo says so with exit code 1."""
    import broken_policies as bp

    demo = _load("demo")
    real = demo.load_run_policy

    def broken_deliverable(run_dir, checkpoint="deliverable"):
        config, policy, label = real(run_dir, checkpoint)
        return (config, bp.negative_z_weight(), label) if checkpoint == "deliverable" else (config, policy, label)

    monkeypatch.setattr(demo, "load_run_policy", broken_deliverable)
    assert demo.main(["--out", str(tmp_path), "--iterations", "1", "--fresh", "3", "--no-video"]) == 1
    import json

    assert not json.loads((tmp_path / "certificate.json").read_text())["ok"]
    assert not json.loads((tmp_path / "report.json").read_text())["certificate_ok"]
    assert "result: FAILED" in capsys.readouterr().out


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
