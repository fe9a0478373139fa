"""The peg's fast physics for training (issue 25 item 4): the fast and the reference scenes
differ only in the stated options, a fast-physics run validates and reports its deliverable in
the reference physics, bad values are refused with a clear error."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from es_impedance.cli import main
from es_impedance.envs.peg_scene import PHYSICS, PHYSICS_FIELDS, PegConfig, build_peg_scene, hole_scene, physics_scene
from es_impedance.envs.rollout import prepare_population, rollout_starts
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import make_policy, make_task, train
from es_impedance.learn.run_config import TrainConfig
from es_impedance.learn.validation import evaluation_starts, validation_starts
from es_impedance.policy.files import load_policy

#: MjOption fields the fast physics may change (and the frame_skip of the config)
STATED_OPTIONS = {"integrator", "timestep"}


def _model_fields(model) -> dict:
    """Every array of the compiled MjModel (sizes, geometry, inertia, contact parameters, ...)."""
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        value = getattr(model, name)
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = value
    return out


def _option_fields(model) -> dict:
    opt = model.opt
    out = {}
    for name in dir(opt):
        if name.startswith("_"):
            continue
        value = getattr(opt, name)
        if callable(value):
            continue
        out[name] = np.array(value).copy()
    return out


@pytest.mark.parametrize("hole", ["sim", "physical"])
def test_fast_and_reference_scenes_differ_only_in_the_stated_options(hole):
    ref_kw = hole_scene({"initial_joint_noise": 0.1}, hole)
    fast_kw = physics_scene(ref_kw, "fast")
    ref_c, fast_c = PegConfig(**ref_kw), PegConfig(**fast_kw)
    # the configs: only integrator, timestep, frame_skip, with the same policy period
    a, b = ref_c.to_dict(), fast_c.to_dict()
    assert {k for k in a if a[k] != b[k]} <= set(PHYSICS_FIELDS)
    assert (fast_c.integrator, fast_c.timestep, fast_c.frame_skip) != (ref_c.integrator, ref_c.timestep,
                                                                        ref_c.frame_skip)
    assert fast_c.timestep * fast_c.frame_skip == pytest.approx(ref_c.timestep * ref_c.frame_skip, abs=1e-15)
    # the compiled models: every array equal, every option equal but the integrator and the timestep
    ref_m, fast_m = build_peg_scene(ref_c)[0], build_peg_scene(fast_c)[0]
    fa, fb = _model_fields(ref_m), _model_fields(fast_m)
    assert fa.keys() == fb.keys() and len(fa) > 100
    differ = [k for k in fa if not np.array_equal(fa[k], fb[k])]
    assert differ == []
    oa, ob = _option_fields(ref_m), _option_fields(fast_m)
    assert oa.keys() == ob.keys()
    stated = {k for k in STATED_OPTIONS if PHYSICS["fast"][k] != PHYSICS["reference"][k]}
    assert "integrator" in stated
    assert {k for k in oa if not np.array_equal(oa[k], ob[k])} == stated
    assert fast_m.opt.integrator == getattr(mujoco.mjtIntegrator, f"mjINT_{PHYSICS['fast']['integrator'].upper()}")
    assert fast_m.opt.timestep == PHYSICS["fast"]["timestep"]
    # the reference physics is the config's defaults
    assert physics_scene(ref_kw, "reference") == {**ref_kw, **PHYSICS["reference"]}
    assert PegConfig(**physics_scene(ref_kw, "reference")) == ref_c


def test_bad_physics_values_are_refused(tmp_path, capsys):
    with pytest.raises(InvalidInputError, match=r"physics: expected one of \('reference', 'fast'\), got 'slow'"):
        physics_scene({}, "slow")
    with pytest.raises(InvalidInputError, match=r"physics: expected one of"):
        physics_scene({}, None)
    with pytest.raises(InvalidInputError, match=r"set \['timestep'\] themselves"):
        physics_scene({"timestep": 0.005}, "fast")
    with pytest.raises(InvalidInputError, match=r"physics: expected one of \('reference', 'fast'\)"):
        TrainConfig("peg", physics="turbo")
    with pytest.raises(InvalidInputError, match=r"physics: expected one of \('reference',\) \(the block2d"):
        TrainConfig("block2d", physics="fast")
    with pytest.raises(InvalidInputError, match=r"set \['integrator'\] themselves"):
        TrainConfig("peg", task_kwargs={"integrator": "Euler"}, physics="fast")
    with pytest.raises(InvalidInputError, match="physics"):
        train(tmp_path / "x", task="peg", iterations=1, physics=["fast"])
    assert not (tmp_path / "x").exists()  # refused before anything was written
    assert main(["train", "block2d", "--physics", "fast", "--iterations", "1", "--out", str(tmp_path / "b")]) == 2
    assert "--physics: the block2d task has no physics variants (only peg)" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    with pytest.raises(SystemExit):  # argparse: not one of the choices
        main(["train", "peg", "--physics", "turbo", "--out", str(tmp_path / "c")])
    assert "invalid choice: 'turbo'" in capsys.readouterr().err


def _evaluate(task_kwargs: dict, thetas: np.ndarray, starts: np.ndarray):
    env = make_task("peg", task_kwargs)
    pop = prepare_population(make_policy("peg", 0), thetas, env.dim, "peg")
    return rollout_starts(env, pop, starts)


def test_fast_physics_cli_run_reports_reference_figures(tmp_path, capsys):
    """A tiny `es-impedance train peg --physics fast` run: summary.json's figures are those of
    the reference physics (re-evaluated here), and differ from the fast scene's."""
    out = tmp_path / "run"
    rc = main(["train", "peg", "--physics", "fast", "--iterations", "2", "--num-samples", "3", "--num-elites", "2",
               "--starts", "1", "--validation", "2", "--validation-every", "1", "--threads", "1", "--quiet",
               "--out", str(out)])
    assert rc == 0
    assert "trained in the fast physics; validated and evaluated" in capsys.readouterr().out
    run = json.loads((out / "run.json").read_text())["config"]
    assert run["physics"] == "fast" and run["task_kwargs"] == {"initial_joint_noise": 0.1}
    summary = json.loads((out / "summary.json").read_text())
    ref_kw = {"initial_joint_noise": 0.1}
    fast_kw = physics_scene(ref_kw, "fast")
    assert summary["physics"]["training"] == "fast" and summary["physics"]["training_task_kwargs"] == fast_kw
    assert summary["task_kwargs"] == ref_kw
    members = np.vstack([load_policy(out / f).get_params()
                         for f in ("final.safetensors", "best.safetensors", "validated.safetensors")])
    fresh = evaluation_starts(make_task("peg", ref_kw), 0)
    ref = _evaluate(ref_kw, members, fresh).returns.reshape(3, -1).mean(axis=1)
    fast = _evaluate(fast_kw, members, fresh).returns.reshape(3, -1).mean(axis=1)
    reported = [summary[k]["fresh_starts"]["mean_return"] for k in ("final_mean", "best_sample", "validated_mean")]
    np.testing.assert_allclose(reported, ref, rtol=1e-12)
    assert np.all(np.abs(ref - fast) > 1e-6 * np.abs(ref))  # the test tells the two physics apart
    nominal = make_task("peg", ref_kw).nominal_starts()
    assert summary["final_mean"]["return"] == pytest.approx(_evaluate(ref_kw, members[:1], nominal).returns[0],
                                                            rel=1e-12)
    assert summary["best_sample"]["return"] == pytest.approx(_evaluate(ref_kw, members[1:2], nominal).returns[0],
                                                             rel=1e-12)
    assert summary["best_sample"]["training_score_physics"] == "fast"
    # the validated mean was chosen on the reference scenes: its recorded score is theirs
    val = summary["validated_mean"]["validation"]
    assert val["scenes"] == [hole_scene(ref_kw, "sim"), hole_scene(ref_kw, "physical")]

    def score(kwargs_of):
        rets = [_evaluate(kwargs_of(h), members[2:], validation_starts(make_task("peg", kwargs_of(h)), 0, 2)).returns
                for h in ("sim", "physical")]
        return float(np.concatenate(rets).mean())

    ref_score = score(lambda h: hole_scene(ref_kw, h))
    fast_score = score(lambda h: physics_scene(hole_scene(ref_kw, h), "fast"))
    assert val["return"] == pytest.approx(ref_score, rel=1e-12)
    assert abs(ref_score - fast_score) > 1e-6 * abs(ref_score)
    # resuming it in another physics is refused, naming the difference
    assert main(["train", "peg", "--iterations", "2", "--num-samples", "3", "--num-elites", "2", "--starts", "1",
                 "--validation", "2", "--validation-every", "1", "--out", str(out)]) == 2
    assert "physics" in capsys.readouterr().err


def test_fast_physics_without_validation_scenes_validates_in_the_reference(tmp_path):
    """train(physics="fast", validation=V) without scenes: the training scene's validation
    runs in the reference physics, not in the fast one."""
    ref_kw = {"initial_joint_noise": 0.1}
    res = train(tmp_path / "r", task="peg", iterations=1, optimizer="cem", task_kwargs=ref_kw, starts=1,
                validation=2, validation_every=1, physics="fast")
    val = res.validated_evaluation["validation"]
    assert val["scenes"] == [ref_kw]
    theta = res.validated_params[None]
    starts = validation_starts(make_task("peg", ref_kw), 0, 2)
    assert val["return"] == pytest.approx(float(_evaluate(ref_kw, theta, starts).returns.mean()), rel=1e-12)
    fast = float(_evaluate(physics_scene(ref_kw, "fast"), theta, starts).returns.mean())
    assert abs(val["return"] - fast) > 1e-6 * abs(fast)
