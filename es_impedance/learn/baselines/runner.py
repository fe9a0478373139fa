"""The same CEM loop as :func:`es_impedance.learn.train`, for any population policy.

:func:`run_cem` trains a policy family that :func:`~es_impedance.learn.train` cannot
build from a task name (the normalizing-flow baseline, the "quadratic only" ablation with
frozen parameters) with exactly the iteration of ``train``: N_s samples (rejection of
samples whose initial action exceeds the actuator limit), the samples AND the current
mean rolled out in one batched call with evaluation seed SeedSequence([seed, k]), CEM
update from the samples' returns, best sample tracked. CEM draws come from
SeedSequence([seed, 0xCE]) as in ``train``.

Frozen parameters: ``frozen`` (bool mask (n,)) sets the CEM std of those entries to 0,
so they keep their initial value in every sample (the elite std of identical values is
0 again).

The tasks' ``rollout_population`` accept only an :class:`~es_impedance.ESPolicy`
(``envs.rollout.check_population`` checks the type). :class:`PopulationAdapter` passes
that check for any object with ``dim``, ``num_params``, ``population_action`` and
``population_centering``; the rollouts then run exactly as for an ESPolicy. (Proposed
core change: let ``check_population`` accept such a protocol instead of the type.)
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...exceptions import InvalidInputError
from ...policy import ESPolicy
from ..cem import CEM, CEMConfig
from ..tasks import make_task

__all__ = ["PopulationAdapter", "CEMRun", "run_cem", "evaluate_population"]


class PopulationAdapter(ESPolicy):
    """Wraps a non-ES population policy so the tasks' batched rollouts accept it.

    Only ``dim``, ``num_params``, ``population_action`` and ``population_centering``
    are provided (delegated to the wrapped policy); ESPolicy's constructor is not run and
    none of its other methods may be used.
    """

    def __init__(self, policy) -> None:  # noqa: D107 - deliberately not calling ESPolicy.__init__
        for name in ("dim", "num_params", "population_action", "population_centering"):
            if not hasattr(policy, name):
                raise InvalidInputError(f"policy: expected an object with {name!r}, got {type(policy).__name__}")
        self.inner = policy
        self.dim = int(policy.dim)
        self.num_params = int(policy.num_params)

    def population_centering(self, thetas):
        return self.inner.population_centering(thetas)

    def population_action(self, thetas, x, v, offsets=None):
        return self.inner.population_action(thetas, x, v, None)

    def __repr__(self) -> str:
        return f"PopulationAdapter({self.inner!r})"


def _as_rollout_policy(policy):
    return policy if isinstance(policy, ESPolicy) else PopulationAdapter(policy)


@dataclass(frozen=True)
class CEMRun:
    """rows: one dict per iteration; final_params: the final CEM mean; best_params: the
    best sample; final/best evaluation: summary dicts of a last rollout of each."""

    rows: list
    final_params: np.ndarray
    best_params: np.ndarray
    best_return: float
    final_evaluation: dict
    best_evaluation: dict
    elapsed_s: float


def _evaluation(res, i) -> dict:
    return {"return": float(res.returns[i]), "success": bool(res.success[i]),
            "success_distance": bool(res.success_distance[i]), "final_distance": float(res.final_distance[i]),
            "max_depth": float(res.max_depth[i])}


def evaluate_population(env, policy, thetas, seed=None, record=False):
    """Batched rollout of ``thetas`` (P, n) of ``policy``'s family on ``env``."""
    return env.rollout_population(_as_rollout_policy(policy), np.atleast_2d(thetas), seed, record=record)


def run_cem(task: str, policy, *, seed: int = 0, iterations: int = 100, init_std: float = 0.15,
            init_mean=None, frozen=None, task_kwargs: dict | None = None, cem: CEMConfig | None = None,
            out=None, record_iterations: tuple[int, ...] = ()) -> CEMRun:
    """Train ``policy``'s family on ``task`` with the CEM (see the module docstring).

    Args:
        task: "block2d" or "peg". policy: the architecture (ESPolicy, NFPolicy, ...);
            its current parameters are the initial mean unless ``init_mean`` is given.
        seed: seeds the CEM draws and the evaluation seeds. iterations, init_std: CEM.
        frozen: optional bool mask (n,) of parameters kept at their initial value.
        cem: a full CEMConfig (overrides iterations and init_std).
        out: optional directory: log.jsonl, summary.json, final/best parameters
            (save_policy for an ESPolicy, NFPolicy.save otherwise).
        record_iterations: iterations whose mean-policy trajectory is stored in
            ``out/traj_<k>.npy`` (obs (T + 1, obs_dim)); -1 = the final mean.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError(f"seed: expected an integer >= 0, got {seed!r}")
    cfg = cem if cem is not None else CEMConfig(iterations=iterations, init_std=init_std)
    env = make_task(task, task_kwargs)
    rp = _as_rollout_policy(policy)
    mean0 = policy.get_params() if init_mean is None else np.asarray(init_mean, dtype=np.float64)
    algo = CEM(mean0, cfg, np.random.default_rng(np.random.SeedSequence([int(seed), 0xCE])))
    if frozen is not None:
        frozen = np.asarray(frozen, dtype=bool)
        if frozen.shape != mean0.shape:
            raise InvalidInputError(f"frozen: expected a bool mask of shape {mean0.shape}, got {frozen.shape}")
        algo.std[frozen] = 0.0
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "log.jsonl").write_text("")
    best_ret, best_theta = -math.inf, mean0.copy()
    rows, elapsed = [], 0.0

    def accept(th):
        return env.initial_action_within_limits(rp, th)

    for k in range(cfg.iterations):
        t0 = time.perf_counter()
        thetas, redraws, still = algo.ask(accept if cfg.reject_initial_action else None)
        eval_seed = int(np.random.SeedSequence([int(seed), k]).generate_state(1)[0])
        rec = out is not None and k in record_iterations
        res = env.rollout_population(rp, np.vstack([thetas, algo.mean[None]]), eval_seed, record=rec)
        if rec:
            np.save(out / f"traj_{k}.npy", res.trajectories.obs[-1])
        samples = res.select(slice(0, -1))
        elite = algo.tell(thetas, samples.returns)
        i = int(np.argmax(samples.returns))
        if samples.returns[i] > best_ret:
            best_ret, best_theta = float(samples.returns[i]), thetas[i].copy()
        wall = time.perf_counter() - t0
        elapsed += wall
        row = {
            "iteration": k, "mean_return": float(samples.returns.mean()), "std_return": float(samples.returns.std()),
            "max_return": float(samples.returns.max()), "elite_return": float(samples.returns[elite].mean()),
            "success_rate": float(samples.success.mean()), "success_distance_rate": float(samples.success_distance.mean()),
            "mean_policy_return": float(res.returns[-1]), "mean_policy_success": bool(res.success[-1]),
            "mean_policy_final_distance": float(res.final_distance[-1]), "best_return": best_ret,
            "cem_std_mean": float(algo.std.mean()), "redraws": int(redraws), "still_rejected": int(still),
            "wall_s": wall, "elapsed_s": elapsed,
        }
        rows.append(row)
        if out is not None:
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(row) + "\n")
    final_seed = int(np.random.SeedSequence([int(seed), cfg.iterations]).generate_state(1)[0])
    rec = out is not None and -1 in record_iterations
    both = env.rollout_population(rp, np.vstack([algo.mean, best_theta]), final_seed, record=rec)
    if rec:
        np.save(out / "traj_final.npy", both.trajectories.obs[0])
    run = CEMRun(rows, algo.mean.copy(), best_theta, best_ret, _evaluation(both, 0), _evaluation(both, 1), elapsed)
    if out is not None:
        _save(policy, algo.mean, out / "final.safetensors")
        _save(policy, best_theta, out / "best.safetensors")
        summary = {"task": task, "seed": int(seed), "iterations": cfg.iterations, "elapsed_s": elapsed,
                   "cem": cfg.to_dict(), "frozen": int(frozen.sum()) if frozen is not None else 0,
                   "policy": repr(policy), "final_mean": run.final_evaluation, "best_sample": run.best_evaluation,
                   "first_mean_success_iteration": next((r["iteration"] for r in rows if r["mean_policy_success"]), None)}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return run


def _save(policy, theta, path) -> None:
    keep = policy.get_params()
    policy.set_params(theta)
    try:
        if isinstance(policy, ESPolicy):
            from ...io import save_policy

            save_policy(policy, path)
        else:
            policy.save(path)
    finally:
        policy.set_params(keep)
