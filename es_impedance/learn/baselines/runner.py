"""Train's loop for any population policy family, with frozen parameters.

:func:`run_cem` trains a policy family that :func:`~es_impedance.learn.train` cannot
build from a task name (the normalizing-flow baseline, the "quadratic only" ablation with
frozen parameters) by calling ``train`` itself in memory (``out=None``): the same
iteration (rejection of samples whose initial action exceeds the actuator limit, the
samples AND the current mean rolled out in one batched call on the iteration's starts,
the optimiser's update from the scores, best sample tracked, draws from SeedSequence([seed,
0xCE])), with CEM by default or any registered optimiser (``optimizer``: its settings).
``run_cem`` only adds its own output files.

Frozen parameters: ``frozen`` (bool mask (n,)) keeps those entries at their initial value
in every sample (the CEM: their std is 0, and stays 0 under a std floor).

Any object with ``dim``, ``num_params``, ``population_action`` and
``population_centering`` can be rolled out (:func:`~es_impedance.envs.rollout.prepare_population`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...exceptions import InvalidInputError
from ...policy.es_policy import ESPolicy
from ..optimizers import spec_for_settings
from ..optimizers.cem import CEMConfig
from ..train import train

__all__ = ["CEMRun", "run_cem", "evaluate_population"]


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


def evaluate_population(env, policy, thetas, seed=None, record=False):
    """Batched rollout of ``thetas`` (P, n) of ``policy``'s family on ``env``."""
    return env.rollout_population(policy, np.atleast_2d(thetas), seed, record=record)


def run_cem(task: str, policy, *, seed: int = 0, iterations: int = 100, init_std: float = 0.15,
            init_mean=None, frozen=None, task_kwargs: dict | None = None, cem: CEMConfig | None = None,
            out=None, record_iterations: tuple[int, ...] = (), starts: int = 1, threads: int = 1,
            optimizer=None) -> CEMRun:
    """Train ``policy``'s family on ``task`` with the CEM (see the module docstring).

    Args:
        task: "block2d" or "peg". policy: the architecture (ESPolicy, NFPolicy, ...);
            its current parameters are the initial mean unless ``init_mean`` is given.
        seed: seeds the CEM draws and the evaluation seeds. iterations, init_std: CEM.
        frozen: optional bool mask (n,) of parameters kept at their initial value.
        cem: a full CEMConfig (overrides iterations and init_std).
        optimizer: the settings of any registered optimiser (overrides cem, iterations and
            init_std; :mod:`es_impedance.learn.optimizers`).
        out: optional directory: log.jsonl, summary.json, final/best parameters
            (save_policy for an ESPolicy, NFPolicy.save otherwise).
        record_iterations: iterations whose mean-policy trajectory is stored in
            ``out/traj_<k>.npy`` (obs (T + 1, obs_dim)); -1 = the final mean.
        starts, threads: as for :func:`~es_impedance.learn.train`.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError(f"seed: expected an integer >= 0, got {seed!r}")
    cfg = optimizer if optimizer is not None else cem if cem is not None else CEMConfig(iterations=iterations,
                                                                                         init_std=init_std)
    name = spec_for_settings(cfg).name
    res = train(None, task, int(seed), optimizer=cfg, task_kwargs=task_kwargs, policy=policy, init_mean=init_mean,
                frozen=frozen, record_iterations=tuple(record_iterations), starts=starts, threads=threads)
    elapsed = res.rows[-1]["elapsed_s"] if res.rows else 0.0
    run = CEMRun(res.rows, res.final_params, res.best_params, res.best_return, res.final_evaluation,
                 res.best_evaluation, elapsed)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in res.rows))
        for k, obs in res.trajectories.items():
            np.save(out / ("traj_final.npy" if k == -1 else f"traj_{k}.npy"), obs)
        _save(policy, res.final_params, out / "final.safetensors")
        _save(policy, res.best_params, out / "best.safetensors")
        n_frozen = int(np.asarray(frozen, dtype=bool).sum()) if frozen is not None else 0
        summary = {"task": task, "seed": int(seed), "iterations": cfg.iterations, "elapsed_s": elapsed,
                   "optimizer": name, name: cfg.to_dict(), "frozen": n_frozen, "policy": repr(policy), "starts": starts,
                   "final_mean": run.final_evaluation, "best_sample": run.best_evaluation,
                   "first_mean_success_iteration": next((r["iteration"] for r in res.rows if r["mean_policy_success"]), None)}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return run


def _save(policy, theta, path) -> None:
    keep = policy.get_params()
    policy.set_params(theta)
    try:
        if isinstance(policy, ESPolicy):
            from ...policy.files import save_policy

            save_policy(policy, path)
        else:
            policy.save(path)
    finally:
        policy.set_params(keep)
