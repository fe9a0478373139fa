"""Baselines and ablation: the generic CEM loop equals train's, the adapter's rollout
equals a gymnasium episode, the ablation configurations, and a PPO smoke run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import make_task, train
from es_impedance.learn.baselines import ABLATIONS, NFPolicy, ablation_setup, evaluate_population, run_cem
from es_impedance.learn.tasks import default_init_std


def test_run_cem_equals_train_for_an_es_policy(tmp_path):
    """The same iteration as es_impedance.learn.train: same samples, same returns."""
    res = train(tmp_path / "t", task="block2d", seed=3, iterations=2)
    policy, theta, frozen = ablation_setup("both", 3)
    assert not frozen.any()
    run = run_cem("block2d", policy, seed=3, iterations=2, init_std=default_init_std("block2d"))
    for a, b in zip(res.rows, run.rows):
        for key in ("mean_return", "max_return", "success_rate", "mean_policy_return", "cem_std_mean", "redraws"):
            assert a[key] == b[key], key
    np.testing.assert_array_equal(run.final_params, res.final_params)


def test_adapter_rollout_equals_gymnasium_episode():
    pol = NFPolicy(2, stiffness=2.0, seed=1)
    env = make_task("block2d")
    res = evaluate_population(env, pol, pol.get_params(), record=True)
    obs, _ = env.reset()
    total = 0.0
    for _ in range(env.horizon):
        obs, r, term, trunc, info = env.step(pol.action(obs[:2], obs[2:]))
        total += r
    assert trunc and not term
    assert math.isclose(res.returns[0], total, rel_tol=1e-10)
    np.testing.assert_allclose(res.trajectories.obs[0, -1], obs, rtol=1e-10, atol=1e-12)
    assert res.success[0] == info["success"]


def test_rollouts_refuse_objects_without_the_population_interface():
    env = make_task("block2d")
    with pytest.raises(InvalidInputError, match="population policy with dim, num_params"):
        evaluate_population(env, object(), np.zeros((1, 3)))


def test_ablation_configurations():
    assert set(ABLATIONS) == {"both", "icnn_only", "quadratic_only"}
    x = np.random.default_rng(0).normal(scale=0.3, size=(20, 2))
    p, theta, frozen = ablation_setup("icnn_only", 0)
    eta = p.layout["eta"]
    assert frozen.sum() == 2 and frozen[eta.offset:eta.stop].all()
    np.testing.assert_array_equal(p.stiffness, [1e-3, 1e-3])
    p, theta, frozen = ablation_setup("quadratic_only", 0)
    pot = p.layout["potential"]
    assert frozen.sum() == pot.stop - pot.offset and not theta[pot.offset:pot.stop].any()
    np.testing.assert_allclose(p.potential(x), 0.5 * np.sum(p.stiffness * x * x, axis=-1), rtol=1e-14, atol=0)
    with pytest.raises(InvalidInputError, match="name"):
        ablation_setup("neither", 0)


@pytest.mark.parametrize("name", ["icnn_only", "quadratic_only"])
def test_frozen_parameters_stay_fixed_under_cem(name, tmp_path):
    import es_impedance as es

    p, theta, frozen = ablation_setup(name, 1)
    run = run_cem("block2d", p, seed=1, iterations=2, init_std=0.25, init_mean=theta, frozen=frozen, out=tmp_path)
    np.testing.assert_array_equal(run.final_params[frozen], theta[frozen])
    np.testing.assert_array_equal(run.best_params[frozen], theta[frozen])
    assert not np.array_equal(run.final_params[~frozen], theta[~frozen])
    loaded = es.load_policy(tmp_path / "final.safetensors")  # an ordinary ES policy file
    np.testing.assert_array_equal(loaded.get_params(), run.final_params)


def test_run_cem_rejects_a_bad_mask():
    p, theta, _ = ablation_setup("both", 0)
    with pytest.raises(InvalidInputError, match="frozen"):
        run_cem("block2d", p, iterations=1, frozen=np.zeros(3, dtype=bool))


def test_ppo_smoke(tmp_path):
    pytest.importorskip("stable_baselines3", reason="ANN-PPO needs the optional extra: pip install 'es_impedance[baselines]'")
    from es_impedance.learn.baselines.ppo import train_ppo

    rows = train_ppo("block2d", seed=0, iterations=1, episodes_per_iteration=1, out=tmp_path)
    assert len(rows) == 1 and rows[0]["episodes"] == 1
    assert np.isfinite(rows[0]["mean_return"]) and 0.0 <= rows[0]["success_rate"] <= 1.0
    assert (tmp_path / "ppo_model.zip").exists()
    with pytest.raises(InvalidInputError, match="task"):
        train_ppo("cartpole", iterations=1)


def test_ppo_trains_from_the_papers_nominal_start_unless_told_otherwise():
    pytest.importorskip("stable_baselines3", reason="ANN-PPO needs the optional extra: pip install 'es_impedance[baselines]'")
    from es_impedance.learn.baselines.ppo import train_ppo

    # the committed PPO curves were made from the nominal start: the default must stay it
    # (the registered default id now starts from the training distribution)
    kw = {"seed": 0, "iterations": 1, "episodes_per_iteration": 2}
    plain = train_ppo("block2d", task_kwargs={"horizon": 20}, **kw)
    exact = train_ppo("block2d", task_kwargs={"horizon": 20, "start_noise": 0.0}, **kw)
    noisy = train_ppo("block2d", task_kwargs={"horizon": 20, "start_noise": 0.05}, **kw)
    assert plain[0]["mean_return"] == exact[0]["mean_return"] != noisy[0]["mean_return"]


def test_ppo_bounds_the_pegs_unbounded_action_space():
    pytest.importorskip("stable_baselines3", reason="ANN-PPO needs the optional extra: pip install 'es_impedance[baselines]'")
    from es_impedance.learn.baselines.ppo import train_ppo

    # the peg env's own action_bound (no wrapper): PPO runs on the finite box
    rows = train_ppo("peg", seed=0, iterations=1, episodes_per_iteration=1, task_kwargs={"horizon": 8}, force_bound=10.0)
    assert len(rows) == 1 and np.isfinite(rows[0]["mean_return"])
    with pytest.raises(InvalidInputError, match="force_bound"):
        train_ppo("peg", iterations=1, task_kwargs={"horizon": 8}, force_bound=math.inf)