"""The 2-D block insertion task (es_impedance/envs/block2d.py): scene facts from the
reference sheet, the reward's sanity values, both success criteria, actuator clipping,
gymnasium registration, and batched rollouts equal to single-environment episodes."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import es_impedance as es
import es_impedance.envs  # noqa: F401  (registers the gymnasium ids)
from es_impedance.envs.block2d import BLOCK_STARTS, Block2DConfig, Block2DInsertion
from es_impedance.envs.rewards import ShapedReward, levine_shape
from es_impedance.exceptions import InvalidInputError


@pytest.fixture(scope="module")
def env():
    return Block2DInsertion()


@pytest.fixture(scope="module")
def population():
    pi = es.ESPolicy(2, (16, 16), (8, 8), seed=0)
    rng = np.random.default_rng(1)
    thetas = pi.get_params() + 0.25 * rng.standard_normal((5, pi.num_params))
    return pi, thetas


def single_episode(env, pi, theta, start=None):
    pi.set_params(theta)
    obs, _ = env.reset(options=None if start is None else {"start": start})
    total, observations, actions = 0.0, [obs], []
    for _ in range(env.horizon):
        u = pi.action(obs[:2], obs[2:])
        obs, r, terminated, truncated, info = env.step(u)
        total += r
        observations.append(obs)
        actions.append(u)
        assert not terminated
    assert truncated
    return total, info, np.array(observations), np.array(actions)


# ---------------------------------------------------------------------- scene
def test_scene_facts(env):
    m = env.model
    assert m.opt.timestep == 0.01
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert np.all(m.opt.gravity == 0.0)
    assert m.opt.iterations == 20
    assert np.allclose(m.dof_damping, 1.0) and np.allclose(m.dof_armature, 0.04)
    assert np.all(m.geom_condim == 1)
    # pair margin 0.002 m: on the block only, since MuJoCo adds the two geoms' margins
    assert m.geom("block").margin == 0.002 and all(m.geom(f"wall_{w}").margin == 0 for w in ("upper", "lower", "back"))
    d = mujoco.MjData(m)
    d.qpos[:] = [0.4, -0.1]
    mujoco.mj_forward(m, d)
    assert d.ncon > 0 and all(c.includemargin == pytest.approx(0.002) for c in d.contact)
    block = m.body("block").id
    assert math.isclose(m.body_mass[block], 1.0)
    assert np.allclose(m.geom("block").size, [0.05, 0.048, 0.05])
    assert np.allclose(m.jnt_range, [[0.0, 1.0], [-1.0, 0.5]])
    assert np.allclose(m.actuator_ctrlrange, [[-5, 5], [-5, 5]]) and np.all(m.actuator_ctrllimited)
    walls = {"upper": ((0.4, 0.05), (0.05, 0.1)), "lower": ((0.4, -0.25), (0.05, 0.1)), "back": ((0.5, -0.1), (0.05, 0.25))}
    for name, (c, hs) in walls.items():
        g = m.geom(f"wall_{name}")
        assert np.allclose(g.pos[:2], c) and np.allclose(g.size[:2], hs)
    # The slot: 100 mm wide for the 96 mm block, mouth at x = 0.35, 0.1 m deep.
    assert math.isclose(env.slot_mouth_x, 0.35) and math.isclose(env.slot_center_y, -0.1)
    assert math.isclose(env.slot_depth, 0.1)
    assert np.allclose(env.goal, [0.4, -0.1]) and env.horizon == 200 and env.config.frame_skip == 1


def test_starts_and_options():
    assert BLOCK_STARTS["default"] == (0.4, -0.7)
    assert BLOCK_STARTS["upper_left"] == (0.1, 0.2) and BLOCK_STARTS["right"] == (0.9, -0.3)
    e = Block2DInsertion(start="right")
    obs, info = e.reset()
    assert np.allclose(obs, [0.5, -0.2, 0.0, 0.0]) and not info["success"]
    obs, _ = e.reset(options={"start": (0.2, 0.1), "velocity": (0.1, 0.0)})
    assert np.allclose(obs, [-0.2, 0.2, 0.1, 0.0])
    assert np.allclose(e.initial_observation("upper_left"), [-0.3, 0.3, 0, 0])


# ---------------------------------------------------------------------- reward
def test_levine_shape_formula():
    d2 = np.array([0.0, 1e-6, 0.36, 4.0])
    literal = 1.0 * d2 + 2.0 * np.log(d2 + 1e-5) - 2.0 * np.log(1e-5)
    assert np.allclose(levine_shape(d2), literal, rtol=1e-12, atol=1e-12)
    assert levine_shape(0.0) == 0.0
    assert np.all(np.diff(levine_shape(np.linspace(0, 1, 50))) > 0)


def test_reward_sanity_values(env):
    obs, _ = env.reset()
    _, r, _, _, _ = env.step(np.zeros(2))
    # shape(0.6) = 0.36 + 2 log(0.36 / 1e-5 + 1) = 21.34
    assert r == pytest.approx(-21.3426, abs=1e-3)
    env.reset()
    total = sum(env.step(np.zeros(2))[1] for _ in range(200))
    # the block does not move: 199 ordinary steps and one final step with 10x position term
    assert total == pytest.approx(-209 * 21.3426, rel=1e-4)
    assert -4.6e3 < total < -4.3e3


def test_reward_terms(env):
    rw = env.reward_fn
    assert (rw.w, rw.v, rw.alpha, rw.velocity, rw.action, rw.final_position) == (1, 2, 1e-5, 0.1, 1e-3, 10)
    env.reset(options={"start": (0.1, 0.2)})
    u = np.array([3.0, -4.0])
    obs, r, *_ = env.step(u)
    expected = -levine_shape(obs[:2] @ obs[:2]) - 0.1 * obs[2:] @ obs[2:] - 1e-3 * 25.0
    assert r == pytest.approx(float(expected), rel=1e-12)


def test_initial_policy_returns_near_sanity_value(env, population):
    pi, thetas = population
    res = env.rollout_population(pi, pi.get_params())
    assert -4.6e3 < res.returns[0] < -3.8e3
    assert np.all(np.abs(res.initial_action) <= 5.0)


# ---------------------------------------------------------------------- success criteria
def test_insertion_depth(env):
    depth = env.insertion_depth
    assert depth([0.4, -0.1]) == pytest.approx(0.1)  # fully inserted
    assert depth([0.33, -0.1]) == pytest.approx(0.03)
    assert depth([0.30, -0.1]) == 0.0  # at the mouth
    assert depth([0.33, -0.12]) == 0.0  # laterally off the slot (would overlap a wall)
    assert depth([0.4, -0.45]) == 0.0  # beside the lower wall, not in the slot
    assert depth([0.82, -0.1]) == 0.0  # behind the back wall
    assert depth(np.array([[0.4, -0.1], [0.0, 0.0]])).shape == (2,)


def test_success_criteria_differ_and_default_is_depth(env):
    # 30 mm deep but 70 mm from the goal: the paper's criterion holds, the code's does not.
    env.reset(options={"start": (0.33, -0.1)})
    *_, info = env.step(np.zeros(2))
    assert info["success_depth"] and not info["success_distance"] and info["success"]
    assert info["max_insertion_depth"] == pytest.approx(0.03, abs=1e-4)
    dist_env = Block2DInsertion(success_criterion="distance")
    dist_env.reset(options={"start": (0.33, -0.1)})
    *_, info = dist_env.step(np.zeros(2))
    assert not info["success"]
    # at the goal both hold
    env.reset(options={"start": (0.4, -0.1)})
    *_, info = env.step(np.zeros(2))
    assert info["success_depth"] and info["success_distance"]
    # blocked under the lower wall: neither
    env.reset(options={"start": (0.4, -0.45)})
    *_, info = env.step(np.array([0.0, 5.0]))
    assert not info["success_depth"] and not info["success_distance"]


# ---------------------------------------------------------------------- actuation
def test_actions_beyond_limit_are_clipped_and_reported():
    a, b = Block2DInsertion(), Block2DInsertion()
    a.reset(options={"start": (0.1, 0.2)})
    b.reset(options={"start": (0.1, 0.2)})
    obs_a, r_a, *_, info_a = a.step(np.array([12.0, -7.0]))
    obs_b, r_b, *_, info_b = b.step(np.array([5.0, -5.0]))
    assert info_a["action_clipped"] and not info_b["action_clipped"]
    assert np.allclose(info_a["applied_action"], [5.0, -5.0])
    assert np.array_equal(obs_a, obs_b)  # MuJoCo applied the clipped force
    assert r_a < r_b  # the penalty sees the commanded force
    assert info_a["clipped_steps"] == 1


def test_initial_action_rejection_test(env, population):
    pi, thetas = population
    big = thetas.copy()
    eta = pi.layout["eta"]
    big[:, eta.offset:eta.stop] = 5.0  # S = 5 N/m, plus the potential's slope at 0.6 m
    big[0, : pi.layout["potential"].stop] *= 30.0
    ok = env.initial_action_within_limits(pi, big)
    u0 = env.rollout_population(pi, big[:1]).initial_action
    assert not ok[0] and np.abs(u0).max() > 5.0
    assert env.initial_action_within_limits(pi, thetas).all()


# ---------------------------------------------------------------------- batched rollout
def test_batched_equals_single_rollouts(population):
    pi, thetas = population
    env = Block2DInsertion()
    res = env.rollout_population(pi, thetas, record=True)
    assert res.size == len(thetas)
    for p in range(len(thetas)):
        total, info, obs, acts = single_episode(env, pi, thetas[p])
        assert res.returns[p] == pytest.approx(total, rel=1e-12, abs=1e-9)
        assert np.allclose(res.trajectories.obs[p], obs, rtol=0, atol=1e-12)
        assert np.allclose(res.trajectories.actions[p], acts, rtol=0, atol=1e-12)
        assert res.success[p] == info["success"] and res.success_distance[p] == info["success_distance"]
        assert res.min_distance[p] == pytest.approx(info["min_distance"], abs=1e-12)
        assert res.max_depth[p] == pytest.approx(info["max_insertion_depth"], abs=1e-12)
        assert np.allclose(res.final_error[p], info["position_error"], atol=1e-12)
    assert np.allclose(res.trajectories.rewards.sum(axis=1), res.returns)


def test_batched_members_are_independent(env, population):
    pi, thetas = population
    res = env.rollout_population(pi, thetas)
    perm = np.array([3, 0, 4, 1, 2])
    res_p = env.rollout_population(pi, thetas[perm])
    assert np.array_equal(res_p.returns, res.returns[perm])
    alone = env.rollout_population(pi, thetas[2])
    assert alone.returns[0] == res.returns[2]


def test_rollout_start_override(env, population):
    pi, thetas = population
    res = env.rollout_population(pi, thetas[:2], start="right")
    total, *_ = single_episode(Block2DInsertion(start="right"), pi, thetas[0])
    assert res.returns[0] == pytest.approx(total, rel=1e-12)


# ---------------------------------------------------------------------- gymnasium
def test_gymnasium_registration_and_checker():
    from gymnasium.utils.env_checker import check_env

    e = gym.make("es_impedance/Block2DInsertionNominal-v0", start="upper_left")
    obs, info = e.reset(seed=0)
    assert obs.shape == (4,) and np.allclose(obs[:2], [-0.3, 0.3])
    assert e.action_space.shape == (2,) and np.allclose(e.action_space.high, 5.0)
    with pytest.warns(UserWarning):
        check_env(e.unwrapped, skip_render_check=True)


# ---------------------------------------------------------------------- bad input
def test_bad_inputs(env, population):
    pi, thetas = population
    with pytest.raises(InvalidInputError, match="thetas"):
        env.rollout_population(pi, thetas[:, :10])
    with pytest.raises(InvalidInputError, match="thetas"):
        bad = thetas.copy()
        bad[0, 0] = np.nan
        env.rollout_population(pi, bad)
    with pytest.raises(InvalidInputError, match="dim 2"):
        env.rollout_population(es.ESPolicy(3, (4,), (4,)), np.zeros((1, es.ESPolicy(3, (4,), (4,)).num_params)))
    with pytest.raises(InvalidInputError, match="policy"):
        env.rollout_population("not a policy", thetas)
    fresh = Block2DInsertion()
    with pytest.raises(InvalidInputError, match="reset"):
        fresh.step(np.zeros(2))
    fresh.reset()
    with pytest.raises(InvalidInputError, match="action"):
        fresh.step(np.array([np.nan, 0.0]))
    with pytest.raises(InvalidInputError, match="action"):
        fresh.step(np.zeros(3))
    with pytest.raises(InvalidInputError, match="start"):
        Block2DInsertion(start="nowhere")
    with pytest.raises(InvalidInputError, match="start"):
        Block2DInsertion(start=(2.0, 0.0))
    with pytest.raises(InvalidInputError, match="horizon"):
        Block2DInsertion(horizon=0)
    with pytest.raises(InvalidInputError, match="success_criterion"):
        Block2DConfig(success_criterion="both")
    with pytest.raises(InvalidInputError, match="alpha"):
        ShapedReward(alpha=0.0)
    with pytest.raises(InvalidInputError, match="options"):
        fresh.reset(options={"qpos": [0, 0]})
    e = Block2DInsertion(horizon=2)
    e.reset()
    e.step(np.zeros(2))
    e.step(np.zeros(2))
    with pytest.raises(InvalidInputError, match="ended"):
        e.step(np.zeros(2))
