"""The RL-ecosystem surface of both tasks: ids registered by ``import es_impedance`` (checked
in fresh interpreters), gymnasium's env checker, float32 observations, the peg's bounded
action space, stable-baselines3 running on both unchanged, seeded resets, and
``render_mode="rgb_array"`` (with a clear error where no OpenGL context exists)."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import es_impedance  # noqa: F401  (registers the ids)
from es_impedance.exceptions import InvalidInputError, RenderError
from es_impedance.envs.registration import task_spec
from es_impedance.envs.render import CameraView, SceneRenderer

BLOCK, PEG = "es_impedance/Block2DInsertion-v0", "es_impedance/PegInHole-v0"
NOMINAL = {BLOCK: "es_impedance/Block2DInsertionNominal-v0", PEG: "es_impedance/PegInHoleNominal-v0"}
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code: str, **env_changes) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    for k, v in env_changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)


# ---------------------------------------------------------------------- registration
def test_ids_register_on_import_es_impedance_in_a_fresh_interpreter():
    code = (
        "import sys, gymnasium as gym, es_impedance\n"
        "assert 'mujoco' not in sys.modules and 'pinocchio' not in sys.modules, 'registration imported the tasks'\n"
        f"e = gym.make({BLOCK!r}); o, _ = e.reset(seed=0); print(type(e.unwrapped).__name__, o.shape)\n"
        f"print(gym.spec({PEG!r}).entry_point)\n"
    )
    r = _python(code)
    assert r.returncode == 0, r.stderr
    assert "Block2DInsertion (4,)" in r.stdout and "es_impedance.envs.peg:PegInHole" in r.stdout


def test_module_prefixed_id_needs_no_import():
    r = _python(f"import gymnasium as gym\ne = gym.make('es_impedance:{BLOCK}')\nprint(e.unwrapped.dim)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "2"


def test_without_the_package_import_the_namespace_is_unknown():
    # the control: gymnasium alone does not know the ids (what the import above fixes)
    r = _python(f"import gymnasium as gym\ngym.make({BLOCK!r})")
    assert r.returncode != 0 and "NamespaceNotFound" in r.stderr


# ---------------------------------------------------------------------- env checker, dtypes
@pytest.mark.parametrize("env_id, kwargs", [
    (BLOCK, {}), (BLOCK, {"observation_dtype": np.float32}), (NOMINAL[BLOCK], {}),
    (BLOCK, {"normalize_actions": True}),
    (PEG, {"horizon": 5}), (PEG, {"horizon": 5, "action_bound": 10.0}), (NOMINAL[PEG], {"horizon": 5}),
    (PEG, {"horizon": 5, "observation_dtype": "float32", "action_bound": 10.0}),
    (PEG, {"horizon": 5, "action_bound": 10.0, "normalize_actions": True}),
])
def test_gymnasium_env_checker(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # the checker reports problems as warnings; allowed: its advice to normalise the action
    # box (our actions are forces in N) and to bound the observations (velocities have no
    # hard bound); the unbounded peg action box is reported (what action_bound fixes)
    advice = ("recommend using a symmetric and normalized space", "Box observation space minimum value is",
              "Box observation space maximum value is")
    problems = [str(w.message) for w in caught if not any(a in str(w.message) for a in advice)]
    if kwargs.get("normalize_actions"):  # [-1, 1]: not even the advice to normalise
        assert not [w for w in caught if "action space" in str(w.message)]
    unbounded = env_id in (PEG, NOMINAL[PEG]) and "action_bound" not in kwargs
    if unbounded:
        assert problems and all("Box action space" in p and "infinity" in p for p in problems), problems
    else:
        assert problems == []
    obs, _ = env.reset(seed=0)
    assert obs.dtype == env.observation_space.dtype == np.dtype(kwargs.get("observation_dtype", np.float64))


def test_float32_observations_are_the_float64_ones_rounded():
    e64 = gym.make(PEG, horizon=3, initial_joint_noise=0.03)
    e32 = gym.make(PEG, horizon=3, initial_joint_noise=0.03, observation_dtype=np.float32)
    for env_seed in (0, 1):
        o64, _ = e64.reset(seed=env_seed)
        o32, _ = e32.reset(seed=env_seed)
        np.testing.assert_array_equal(o32, o64.astype(np.float32))
        a = np.array([1.0, -2.0, 0.5])
        np.testing.assert_array_equal(e32.step(a)[0], e64.step(a)[0].astype(np.float32))


@pytest.mark.parametrize("bad", [np.int64, "float16", object, None])
def test_bad_observation_dtype_is_refused(bad):
    with pytest.raises(InvalidInputError, match="observation_dtype"):
        gym.make(BLOCK, observation_dtype=bad)


# ---------------------------------------------------------------------- bounded peg actions
def test_peg_action_bound_gives_a_finite_box_and_reports_clipping():
    bounded = gym.make(PEG, horizon=4, action_bound=2.0)
    free = gym.make(PEG, horizon=4)
    assert np.array_equal(bounded.action_space.high, [2.0, 2.0, 2.0]) and not np.isfinite(free.action_space.high).any()
    bounded.reset(seed=0)
    free.reset(seed=0)
    inside = np.array([1.0, -1.5, 0.5])
    ob, rb, *_, ib = bounded.step(inside)
    of, rf, *_, _ = free.step(inside)
    np.testing.assert_array_equal(ob, of)
    assert rb == rf and ib["action_clipped"] is False
    big = np.array([5.0, -1.0, -7.0])
    ob, rb, *_, ib = bounded.step(big)
    of, rf, *_, inf_ = free.step(np.array([2.0, -1.0, -2.0]))  # what the bound applies
    np.testing.assert_array_equal(ob, of)
    assert ib["action_clipped"] is True and inf_["action_clipped"] is False
    np.testing.assert_array_equal(ib["applied_action"], [2.0, -1.0, -2.0])
    assert rb < rf  # the effort penalty sees the commanded force


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, "10", True])
def test_bad_action_bound_is_refused(bad):
    with pytest.raises(InvalidInputError, match="action_bound"):
        gym.make(PEG, action_bound=bad)


# ---------------------------------------------------------------------- stable-baselines3
def test_sb3_refuses_the_unbounded_peg_and_runs_on_both_tasks_unchanged():
    pytest.importorskip("stable_baselines3", reason="needs the optional extra: pip install 'es_impedance[baselines]'")
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    with pytest.raises(AssertionError, match="finite"):  # the reason the bound exists
        PPO("MlpPolicy", gym.make(PEG, horizon=8), device="cpu")
    for env in (gym.make(BLOCK, horizon=16, observation_dtype=np.float32),
                gym.make(PEG, horizon=8, action_bound=10.0, observation_dtype=np.float32)):
        model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=32)
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action.astype(env.action_space.dtype))
        assert np.isfinite(env.step(action)[1])


# ---------------------------------------------------------------------- seeded resets
@pytest.mark.parametrize("env_id, distribution", [
    (PEG, {"initial_joint_noise": 0.05}), (BLOCK, {"start_noise": 0.05}), (BLOCK, {"start": "default,upper_left,right"}),
])
def test_reset_seed_draws_from_the_configured_start_distribution(env_id, distribution):
    env = gym.make(env_id, horizon=2, **distribution)
    draws = [env.reset(seed=s)[0] for s in range(6)]
    assert len({tuple(np.round(o, 12)) for o in draws}) > 1  # seeds give different starts
    np.testing.assert_array_equal(env.reset(seed=0)[0], draws[0])  # the same seed, the same start
    fixed = gym.make(NOMINAL[env_id], horizon=2)  # no distribution: every seed gives the nominal start
    np.testing.assert_array_equal(fixed.reset(seed=0)[0], fixed.reset(seed=1)[0])


# ---------------------------------------------------------------------- gym conventions
BUILTIN = [task_spec("block2d"), task_spec("peg")]


@pytest.mark.parametrize("spec", BUILTIN, ids=lambda s: s.name)
def test_default_ids_start_from_the_training_distribution_and_nominal_ids_do_not(spec):
    noisy, nominal = gym.make(spec.gym_id, horizon=2), gym.make(spec.nominal_gym_id, horizon=2)
    # the registered noise is the one `es-impedance train` uses by default (its TaskSpec)
    assert spec.start_noise(noisy.unwrapped.config) == spec.robust_noise > 0
    assert spec.start_noise(nominal.unwrapped.config) == 0.0
    o3, o4 = noisy.reset(seed=3)[0], noisy.reset(seed=4)[0]
    assert not np.array_equal(o3, o4)
    np.testing.assert_array_equal(noisy.reset(seed=3)[0], o3)  # the same seed, the same start
    n3, n4 = nominal.reset(seed=3)[0], nominal.reset(seed=4)[0]
    np.testing.assert_array_equal(n3, n4)
    start = nominal.unwrapped.nominal_starts()[0]
    if spec.name == "block2d":
        np.testing.assert_array_equal(n3[:2], start - nominal.unwrapped.goal)
    else:
        np.testing.assert_array_equal(nominal.unwrapped.data.qpos, start)
    # a keyword overrides the registered noise
    assert spec.start_noise(gym.make(spec.gym_id, horizon=2, **{spec.noise_field: 0.0}).unwrapped.config) == 0.0


@pytest.mark.parametrize("spec", BUILTIN, ids=lambda s: s.name)
def test_max_episode_steps_is_the_horizon_and_the_episode_truncates_there_once(spec):
    for gym_id in (spec.gym_id, spec.nominal_gym_id):
        env = gym.make(gym_id)
        assert env.spec.max_episode_steps == gym.spec(gym_id).max_episode_steps == spec.horizon
        assert env.unwrapped.horizon == spec.config_class().horizon == spec.horizon
    env = gym.make(spec.nominal_gym_id) if spec.name == "block2d" else gym.make(spec.nominal_gym_id, horizon=12,
                                                                                max_episode_steps=12)
    T = env.unwrapped.horizon
    env.reset(seed=0)
    flags = [env.step(np.zeros(env.action_space.shape))[2:4] for _ in range(T)]
    assert [t for t, (term, trunc) in enumerate(flags, 1) if term or trunc] == [T]
    assert flags[-1] == (False, True)  # truncated (a time limit), not terminated


@pytest.mark.parametrize("gym_id, physical, unit_action", [
    (NOMINAL[BLOCK], {}, [1.0, -1.0]), (NOMINAL[PEG], {"action_bound": 10.0}, [1.0, -1.0, 0.25]),
])
def test_normalised_actions_map_onto_the_limits(gym_id, physical, unit_action):
    kw = {"horizon": 4, **physical}
    plain, norm = gym.make(gym_id, **kw), gym.make(gym_id, normalize_actions=True, **kw)
    limit = plain.action_space.high
    assert np.array_equal(norm.action_space.low, -np.ones_like(limit)) and np.array_equal(norm.action_space.high,
                                                                                          np.ones_like(limit))
    assert norm.action_space.dtype == plain.action_space.dtype
    plain.reset(seed=0)
    norm.reset(seed=0)
    a = np.array(unit_action)
    for normalised, force in ((a, a * limit), (2.0 * a, 2.0 * a * limit), (-0.5 * a, -0.5 * a * limit)):
        # +-1 is the limit, and beyond it the same force beyond the limit (clipped and reported as such)
        on, rn, *_, inn = norm.step(normalised)
        op, rp, *_, inp = plain.step(force)
        np.testing.assert_array_equal(on, op)
        assert rn == rp and inn["action_clipped"] == inp["action_clipped"] == bool(np.any(np.abs(normalised) > 1))
        np.testing.assert_array_equal(inn["applied_action"], inp["applied_action"])
    with pytest.raises(InvalidInputError, match="action"):
        norm.step(np.full(len(a), np.nan))


def test_normalised_actions_refuse_an_unbounded_box_and_a_non_boolean():
    with pytest.raises(InvalidInputError, match="normalize_actions.*action_bound"):
        gym.make(PEG, normalize_actions=True)
    with pytest.raises(InvalidInputError, match="normalize_actions"):
        gym.make(BLOCK, normalize_actions="yes")


def _documented_info_keys(cls) -> tuple[set, set]:
    """(keys of reset's and step's info, keys only in step's) from the class docstring's table."""
    lines = [line.strip() for line in cls.__doc__.split("Info of")[1].splitlines()]
    rules = [i for i, line in enumerate(lines) if line.startswith("====")]
    body = lines[rules[1] + 1:rules[2]]  # the rows between the header's rule and the closing one
    rows = [re.fullmatch(r"``(\w+)``\s+\S+\s+(.*)", line).groups() for line in body]
    return {k for k, _ in rows}, {k for k, meaning in rows if meaning.startswith("step:")}


@pytest.mark.parametrize("gym_id, kwargs", [(BLOCK, {}), (PEG, {"horizon": 2})])
def test_the_documented_info_keys_are_the_info_keys(gym_id, kwargs):
    env = gym.make(gym_id, **kwargs)
    keys, step_only = _documented_info_keys(type(env.unwrapped))
    assert set(env.reset(seed=0)[1]) == keys - step_only
    assert set(env.step(np.zeros(env.action_space.shape))[-1]) == keys


# ---------------------------------------------------------------------- rendering
def test_render_rgb_array_frames_follow_the_state():
    env = gym.make(BLOCK, render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    f0 = env.render()
    assert f0.shape == (120, 160, 3) and f0.dtype == np.uint8 and f0.std() > 5  # not a blank image
    for _ in range(40):
        env.step(np.array([0.0, 5.0]))
    f1 = env.render()
    assert np.abs(f1.astype(int) - f0).sum() > 0  # the block moved in the picture
    env.close()
    peg = gym.make(PEG, horizon=3, render_mode="rgb_array", render_size=(96, 64))
    peg.reset(seed=0)
    frame = peg.render()
    assert frame.shape == (64, 96, 3) and frame.std() > 5
    peg.close()


def test_render_errors_name_the_argument():
    from es_impedance.envs import Block2DInsertion

    for bad in ("human", "rgb", 1):
        with pytest.raises(InvalidInputError, match="render_mode"):
            Block2DInsertion(render_mode=bad)
    env = gym.make(BLOCK).unwrapped
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="render_mode='rgb_array'"):
        env.render()
    with pytest.raises(InvalidInputError, match="width"):
        gym.make(BLOCK, render_mode="rgb_array", render_size=(4000, 100))
    with pytest.raises(InvalidInputError, match="render_size"):
        gym.make(BLOCK, render_mode="rgb_array", render_size=(0, 100))
    with pytest.raises(InvalidInputError, match="camera.distance"):
        CameraView((0.0, 0.0, 0.0), -1.0, 0.0, -90.0)
    with pytest.raises(InvalidInputError, match="camera"):
        SceneRenderer(env.model, "top")


def test_without_gl_the_error_names_the_fix():
    code = (
        "import gymnasium as gym, es_impedance\n"
        f"e = gym.make({BLOCK!r}, render_mode='rgb_array'); e.reset(seed=0)\n"
        "try:\n    e.render()\nexcept es_impedance.RenderError as exc:\n    print('RenderError:', exc)\n"
    )
    r = _python(code, MUJOCO_GL=None, DISPLAY=None, WAYLAND_DISPLAY=None)
    assert r.returncode == 0, r.stderr
    assert "RenderError:" in r.stdout and "MUJOCO_GL=egl" in r.stdout
    assert issubclass(RenderError, es_impedance.ESImpedanceError)
