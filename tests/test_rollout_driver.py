"""The one rollout driver (es_impedance/envs/rollout.py): threaded rollouts equal serial
ones exactly, robust (K-start) scores equal K separate single-start evaluations, one
prepared population per CEM iteration, start distributions drawn deterministically by
reset(seed=...), and a lazy ``es_impedance.envs``.

Each guarantee is checked by a predicate that is also shown to reject a deliberately
broken fixture (a batch-dependent task, start-major episode order, a seed-blind reset, an
eager import)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from es_impedance.envs.block2d import Block2DInsertion
from es_impedance.envs.peg import PegInHole
from es_impedance.envs.rollout import (
    Population,
    RolloutResult,
    mean_over_starts,
    prepare_population,
    rollout_starts,
    run_episodes,
)
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEM, CEMConfig, make_policy, train
from es_impedance.learn.train import iteration_starts

FIELDS = ("returns", "success", "success_depth", "success_distance", "final_error", "final_distance",
          "min_distance", "max_depth", "final_depth", "clipped_steps", "initial_action")


def identical(a: RolloutResult, b: RolloutResult) -> bool:
    """Every field bit-for-bit equal (trajectories too, when both recorded)."""
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in FIELDS)
    if a.trajectories is not None and b.trajectories is not None:
        same &= all(np.array_equal(getattr(a.trajectories, k), getattr(b.trajectories, k))
                    for k in ("obs", "actions", "rewards"))
    return bool(same)


def population(task, n, seed=1, std=0.2):
    pi = make_policy(task, 0)
    thetas = pi.get_params() + std * np.random.default_rng(seed).standard_normal((n, pi.num_params))
    return pi, thetas


# ---------------------------------------------------------------------- threads == serial
def test_threaded_block_rollouts_equal_serial_exactly():
    env = Block2DInsertion(start_noise=0.05)
    pi, thetas = population("block2d", 5)
    pop = prepare_population(pi, thetas, 2, "block2d")
    starts = env.draw_starts(np.random.default_rng(3), 5)
    serial = run_episodes(env, pop, starts, record=True, threads=1)
    for k in (2, 3):
        assert identical(serial, run_episodes(env, pop, starts, record=True, threads=k))


def test_threaded_peg_rollouts_equal_serial_exactly():
    env = PegInHole(horizon=12, initial_joint_noise=0.03)
    pi, thetas = population("peg", 3)
    pop = prepare_population(pi, thetas, 3, "peg")
    starts = env.draw_starts(np.random.default_rng(4), 3)
    serial = run_episodes(env, pop, starts, record=True, threads=1)
    assert identical(serial, run_episodes(env, pop, starts, record=True, threads=2))
    # the public entry point with threads gives the same numbers as well
    assert identical(env.rollout_population(pi, thetas), env.rollout_population(pi, thetas, threads=2))


class _BatchDependentBlock(Block2DInsertion):
    """Broken fixture: returns normalised by the batch mean (a reduction across episodes),
    so a chunk's numbers depend on which episodes share it."""

    def episode_batch(self, starts, slot=0, record=False):
        batch = super().episode_batch(starts, slot, record)
        finish = batch.finish

        def broken_finish(rec):
            res = finish(rec)
            return RolloutResult(**{**{k: getattr(res, k) for k in FIELDS}, "returns": res.returns - res.returns.mean()})

        batch.finish = broken_finish
        return batch


def test_threaded_equality_check_rejects_a_batch_dependent_task():
    env = _BatchDependentBlock(horizon=20)
    pi, thetas = population("block2d", 4)
    pop = prepare_population(pi, thetas, 2, "block2d")
    starts = np.tile(env.nominal_starts(), (4, 1))
    assert not identical(run_episodes(env, pop, starts, threads=1), run_episodes(env, pop, starts, threads=2))


def test_driver_refuses_bad_arguments():
    env = Block2DInsertion(horizon=5)
    pi, thetas = population("block2d", 2)
    pop = prepare_population(pi, thetas, 2, "block2d")
    with pytest.raises(InvalidInputError, match="threads"):
        run_episodes(env, pop, np.tile(env.nominal_starts(), (2, 1)), threads=0)
    with pytest.raises(InvalidInputError, match="starts: expected 2 starts"):
        run_episodes(env, pop, env.nominal_starts())
    with pytest.raises(InvalidInputError, match="joint ranges"):
        run_episodes(env, pop, [[2.0, 0.0], [0.4, -0.7]])
    with pytest.raises(InvalidInputError, match="population: expected a Population"):
        run_episodes(env, thetas, np.tile(env.nominal_starts(), (2, 1)))
    peg, pi3 = PegInHole(horizon=5), make_policy("peg", 0)
    with pytest.raises(InvalidInputError, match="starts: expected"):
        run_episodes(peg, prepare_population(pi3, pi3.get_params(), 3, "peg"), np.zeros((1, 3)))


# ---------------------------------------------------------------------- robust == K separate
def separate_scores(env, pi, thetas, starts) -> np.ndarray:
    """(P,) mean return over the starts, one single-start evaluation per start."""
    per_start = [env.rollout_population(pi, thetas, start=tuple(s)).returns for s in starts]
    return np.mean(np.stack(per_start, axis=1), axis=1)


def _start_major_rollout(env, pop, starts, **kw):
    """Broken fixture: episodes ordered start-major (member p K + k is not member p)."""
    K = starts.shape[0]
    tiled = np.repeat(starts, pop.size, axis=0)
    return run_episodes(env, pop.repeat(K), tiled, **kw)


@pytest.mark.parametrize("rollout", [rollout_starts, _start_major_rollout], ids=["driver", "broken"])
def test_robust_scores_equal_k_single_start_evaluations(rollout):
    env = Block2DInsertion(start="default,upper_left,right", horizon=60)
    pi, thetas = population("block2d", 3)
    starts = env.nominal_starts()
    res = rollout(env, prepare_population(pi, thetas, 2, "block2d"), starts)
    same = np.array_equal(mean_over_starts(res, 3), separate_scores(env, pi, thetas, starts))
    assert same == (rollout is rollout_starts)


def test_robust_cem_iteration_equals_k_separate_evaluations():
    """train's first iteration with K = 3 noisy starts: its sample scores are the means of K
    separate single-start evaluations of the same samples on the iteration's starts."""
    kw = {"start_noise": 0.05, "horizon": 60}
    res = train(None, "block2d", seed=2, iterations=1, starts=3, task_kwargs=kw)
    env = Block2DInsertion(**kw)
    starts = iteration_starts(env, 2, 0, 3)
    assert len({tuple(s) for s in starts}) == 3  # three different noisy starts
    pi = make_policy("block2d", 2)
    cfg = CEMConfig(init_std=0.25, iterations=1)
    algo = CEM(pi.get_params(), cfg, np.random.default_rng(np.random.SeedSequence([2, 0xCE])))
    thetas, _, _ = algo.ask(lambda th: env.initial_action_within_limits(pi, th, starts=starts))
    scores = separate_scores(env, pi, thetas, starts)
    row = res.rows[0]
    assert row["max_return"] == scores.max() and row["min_return"] == scores.min()
    assert row["mean_return"] == float(scores.mean())


# ---------------------------------------------------------------------- one prepared population
class _CountingPolicy:
    """Wraps an ESPolicy and counts the rows it centres."""

    def __init__(self, inner) -> None:
        self.inner, self.centred = inner, 0
        self.dim, self.num_params = inner.dim, inner.num_params

    def get_params(self):
        return self.inner.get_params()

    def population_centering(self, thetas):
        self.centred += np.atleast_2d(thetas).shape[0]
        return self.inner.population_centering(thetas)

    def population_action(self, thetas, x, v, offsets=None):
        return self.inner.population_action(thetas, x, v, offsets)

    def population_action_prepared(self, thetas, x, v, offsets):
        return self.inner.population_action_prepared(thetas, x, v, offsets)


def test_one_prepared_population_per_iteration():
    pol = _CountingPolicy(make_policy("block2d", 0))
    res = train(None, "block2d", seed=0, iterations=2, policy=pol, task_kwargs={"horizon": 30})
    sampled = sum(15 + r["redraws"] + 1 for r in res.rows)  # samples, redraws, the mean
    final = 2  # final mean and best sample, prepared once for both evaluations
    assert pol.centred == sampled + final
    # broken fixture: validating for the rejection test and again in the rollout centres twice
    pol2 = _CountingPolicy(make_policy("block2d", 0))
    env = Block2DInsertion(horizon=30)
    th = np.tile(pol2.get_params(), (4, 1))
    env.initial_action_within_limits(pol2, th)
    env.rollout_population(pol2, th)
    assert pol2.centred == 8 != 4


def test_population_select_and_repeat_keep_rows():
    pi, thetas = population("block2d", 3)
    pop = prepare_population(pi, thetas, 2, "block2d")
    assert isinstance(pop.select(slice(1, 2)), Population) and pop.select(slice(1, 2)).size == 1
    np.testing.assert_array_equal(pop.repeat(2).thetas, np.repeat(thetas, 2, axis=0))


# ---------------------------------------------------------------------- start distributions
def first_obs(env, seed):
    return env.reset(seed=seed)[0]


class _SeedBlindBlock(Block2DInsertion):
    """Broken fixture: reset ignores the seed."""

    def reset(self, *, seed=None, options=None):
        return super().reset(seed=0, options=options)


@pytest.mark.parametrize("cls", [Block2DInsertion, _SeedBlindBlock], ids=["env", "broken"])
def test_block_reset_draws_from_the_configured_distribution(cls):
    env = cls(start="default,right", start_noise=0.05)
    a, b = first_obs(env, 0), first_obs(env, 1)
    assert np.array_equal(a, first_obs(env, 0))  # deterministic per seed
    assert (not np.array_equal(a, b)) == (cls is Block2DInsertion)


def test_block_start_distribution_statistics_and_validation():
    env = Block2DInsertion(start_noise=0.05)
    draws = env.draw_starts(np.random.default_rng(0), 400)
    np.testing.assert_allclose(draws.mean(axis=0), [0.4, -0.7], atol=0.01)
    np.testing.assert_allclose(draws.std(axis=0), [0.05, 0.05], rtol=0.15)
    assert not any(env._overlaps_wall(p) for p in draws)
    assert not np.array_equal(*(first_obs(env, s)[:2] for s in (3, 4)))
    named = Block2DInsertion(start="default,upper_left,right")
    np.testing.assert_array_equal(named.draw_starts(np.random.default_rng(0), 3), [[0.4, -0.7], [0.1, 0.2], [0.9, -0.3]])
    assert named.config.to_dict()["start"] == [[0.4, -0.7], [0.1, 0.2], [0.9, -0.3]]
    nominal = Block2DInsertion()
    assert np.array_equal(first_obs(nominal, 0), first_obs(nominal, 1))  # no distribution configured
    with pytest.raises(InvalidInputError, match="start_noise"):
        Block2DInsertion(start_noise=-0.1)
    with pytest.raises(InvalidInputError, match="start"):
        Block2DInsertion(start="default,nowhere")


def test_peg_reset_draws_from_the_configured_distribution():
    env = PegInHole(initial_joint_noise=0.05, horizon=5)
    a, b = first_obs(env, 0), first_obs(env, 1)
    assert np.array_equal(a, first_obs(env, 0)) and not np.array_equal(a, b)
    q = env.draw_starts(np.random.default_rng(0), 50)
    assert q.shape == (50, env.nq) and np.all(q >= env.robot.lower) and np.all(q <= env.robot.upper)
    np.testing.assert_allclose((q - env.q_start).std(), 0.05, rtol=0.2)


# ---------------------------------------------------------------------- lazy imports
HEAVY = ("mujoco", "pinocchio")


def heavy_modules_after(statement: str) -> list[str]:
    code = f"import sys; {statement}; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return out.split()


def test_envs_package_imports_nothing_heavy():
    assert heavy_modules_after("import es_impedance.envs") == []
    # the check detects an eager import (the task module itself loads MuJoCo)
    assert "mujoco" in heavy_modules_after("import es_impedance.envs.block2d")
