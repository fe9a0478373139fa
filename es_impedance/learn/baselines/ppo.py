"""ANN-PPO baseline with stable-baselines3 (optional extra ``pip install es_impedance[baselines]``).

The paper's settings: an MLP Gaussian policy (and value function) with hidden sizes
(16, 16) on the block and (32, 32) on the peg (the tasks' ``ppo_hidden``: a task without it
has no PPO baseline), tanh activations, initial action std 2.0
(``log_std_init = ln 2``), 15 episodes per iteration (``n_steps = 15 T`` with one
environment), every other setting the stable-baselines3 default (learning rate 3e-4,
batch 64, 10 epochs, gamma 0.99, GAE lambda 0.95, clip 0.2). It runs on the same
gymnasium environments as the CEM, from the paper's single start (the tasks'
``nominal_gym_id``: ``es_impedance/Block2DInsertionNominal-v0``,
``es_impedance/PegInHoleNominal-v0``, no start noise unless ``task_kwargs`` give it, as the
runs of experiments/results.json were made); stable-baselines3 clips the sampled action to the
action space (block: +-5 N; a task with an unbounded action space is made with its
``action_bound_option``, the peg's ``action_bound = force_bound`` = 10 N per axis, a finite box).

One "iteration" = one rollout of n_steps followed by the PPO update; :func:`train_ppo`
records per iteration the mean return and the success rate of the 15 episodes it
collected (the task's default success criterion, ``info["success"]`` at the episode's
last step) and the distance criterion.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ...exceptions import InvalidInputError

__all__ = ["ppo_tasks", "sb3_available", "train_ppo"]


def ppo_tasks() -> dict:
    """name -> TaskSpec of the tasks with a PPO baseline (``ppo_hidden``)."""
    from ...envs.registration import task_specs

    return {s.name: s for s in task_specs() if s.ppo_hidden is not None}


def sb3_available() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def train_ppo(task: str = "block2d", seed: int = 0, iterations: int = 100, *, episodes_per_iteration: int = 15,
              out=None, task_kwargs: dict | None = None, force_bound: float = 10.0, torch_threads: int = 1,
              verbose: int = 0) -> list[dict]:
    """Train ANN-PPO on ``task`` for ``iterations`` rollouts of ``episodes_per_iteration``
    episodes; returns one row per iteration (and writes ``out/log.jsonl``,
    ``out/summary.json`` and ``out/ppo_model.zip`` when ``out`` is given).

    force_bound: stable-baselines3 needs a bounded action space; a task whose action space is
    unbounded (the peg: a Cartesian force in N) is made with its ``action_bound_option`` =
    force_bound: the box [-force_bound, force_bound]^dim (N), to which the sampled forces are
    clipped."""
    tasks = ppo_tasks()
    if task not in tasks:
        raise InvalidInputError(f"task: expected one of {tuple(tasks)} (the tasks with a PPO baseline), got {task!r}")
    spec = tasks[task]
    try:
        import gymnasium as gym
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError:
        raise InvalidInputError(
            "train_ppo needs stable-baselines3: pip install 'es_impedance[baselines]'"
        ) from None

    torch.set_num_threads(int(torch_threads))
    options = {}
    if spec.action_bound_option is not None:  # its action space is unbounded unless given the env's own bound
        if isinstance(force_bound, bool) or not isinstance(force_bound, (int, float)) or not (
                math.isfinite(force_bound) and force_bound > 0):
            raise InvalidInputError(f"force_bound: expected a finite number > 0 (N), got {force_bound!r}")
        options[spec.action_bound_option] = float(force_bound)
    env = gym.make(spec.nominal_gym_id, **(task_kwargs or {}), **options)
    horizon = env.unwrapped.horizon
    n_steps = int(episodes_per_iteration) * horizon
    rows: list[dict] = []
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "log.jsonl").write_text("")

    class _Tracker(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ep_returns, self.ep_success, self.ep_dist = [], [], []
            self.t0 = time.perf_counter()
            self.t_start = self.t0

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                if done:
                    self.ep_returns.append(float(info["episode"]["r"]))
                    self.ep_success.append(bool(info["success"]))
                    self.ep_dist.append(bool(info["success_distance"]))
            return True

        def _on_rollout_end(self) -> None:
            now = time.perf_counter()
            r = np.array(self.ep_returns) if self.ep_returns else np.array([math.nan])
            row = {"iteration": len(rows), "episodes": len(self.ep_returns), "mean_return": float(r.mean()),
                   "std_return": float(r.std()), "max_return": float(r.max()),
                   "success_rate": float(np.mean(self.ep_success)) if self.ep_success else 0.0,
                   "success_distance_rate": float(np.mean(self.ep_dist)) if self.ep_dist else 0.0,
                   "wall_s": now - self.t0, "elapsed_s": now - self.t_start}
            rows.append(row)
            if out is not None:
                with open(out / "log.jsonl", "a") as f:
                    f.write(json.dumps(row) + "\n")
            self.ep_returns, self.ep_success, self.ep_dist = [], [], []
            self.t0 = now

    model = PPO(
        "MlpPolicy", env, n_steps=n_steps, seed=int(seed), verbose=verbose, device="cpu",
        policy_kwargs={"net_arch": {"pi": list(spec.ppo_hidden), "vf": list(spec.ppo_hidden)},
                       "activation_fn": torch.nn.Tanh, "log_std_init": math.log(2.0)},
    )
    t0 = time.perf_counter()
    # learn() collects a rollout then updates; total = iterations full rollouts.
    model.learn(total_timesteps=int(iterations) * n_steps, callback=_Tracker())
    wall = time.perf_counter() - t0
    if out is not None:
        model.save(str(out / "ppo_model.zip"))
        summary = {"task": task, "seed": int(seed), "iterations": len(rows), "n_steps": n_steps, "wall_s": wall,
                   "final_success_rate": rows[-1]["success_rate"] if rows else None,
                   "final_mean_return": rows[-1]["mean_return"] if rows else None}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    env.close()
    return rows
