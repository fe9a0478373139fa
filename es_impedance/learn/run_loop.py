"""The loop of one training run (:func:`~es_impedance.learn.train` builds it): its
environment, backends and state, the iterations (ask, roll out, validate, tell, log, save:
the module docstring of :mod:`es_impedance.learn.train`) and the final evaluation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..envs.rollout import mean_over_starts
from ..exceptions import InvalidInputError
from .backends import EvaluationBackend, make_backend
from .candidates import PreparedRows
from .optimizers import spec_for_settings
from .run_config import TrainConfig
from .run_dir import RunState, load_state, save_policy_file, save_state, write_json
from .run_log import append_log, truncate_logs
from .validation import Validation, better, final_evaluation

__all__ = ["ScoreOverflowError", "TrainResult", "TrainingRun", "iteration_starts"]


class ScoreOverflowError(InvalidInputError):
    """An iteration's sample scores are not finite (an overflow): the run stops before it
    writes that iteration, so its directory still holds the last good one."""


@dataclass(frozen=True)
class TrainResult:
    """Outcome of :func:`train`: the run directory, the log rows, the final mean and the
    best sample (flat parameter vectors) and their evaluations (summary dicts)."""

    out: Path
    rows: list
    final_params: np.ndarray
    best_params: np.ndarray
    best_return: float
    final_evaluation: dict
    best_evaluation: dict
    resumed_from: int
    trajectories: dict = field(default_factory=dict)
    validated_params: np.ndarray | None = None
    validated_evaluation: dict = field(default_factory=dict)


def iteration_starts(env, seed: int, k: int, K: int) -> np.ndarray:
    """The K starts of iteration k (common to all samples): ``env.draw_starts`` with the
    generator SeedSequence([seed, k]); K = 1 without noise is the nominal start."""
    return env.draw_starts(np.random.default_rng(np.random.SeedSequence([seed, k])), K)


class TrainingRun:
    """One call of :func:`~es_impedance.learn.train`: the run's settings, environment,
    backends and state (``out`` None: in memory)."""

    def __init__(self, out, config: TrainConfig, policy, env, custom: bool, record_iterations) -> None:
        self.out, self.config, self.policy, self.env, self.custom = out, config, policy, env, custom
        self.record_iterations = tuple(record_iterations)
        self.spec = spec_for_settings(config.optimizer)
        self.validating = config.validation > 0
        self.trajectories: dict = {}
        self.backend = self.checker = None
        self.own_backend = False
        # where the deliverable is validated and evaluated: the training scene, or the reference
        # physics when the training rollouts run in another (config.physics)
        self.reference_env = env if config.reference_physics else None
        self.reference_backend = None

    # ------------------------------------------------------------------ setup
    def resume_or_start(self, mean0: np.ndarray, frozen) -> None:
        saved = None if self.out is None else load_state(self.out, self.policy.num_params)
        if saved is None:
            rng = np.random.default_rng(np.random.SeedSequence([self.config.seed, 0xCE]))
            self.state = RunState.start(self.spec.optimizer(mean0, self.config.optimizer, rng, frozen=frozen))
            self.rows = []
            if self.out is not None:
                truncate_logs(self.out, 0)
        else:
            self.state = saved
            saved.optimizer.config = self.config.optimizer  # the run's settings (iterations may have grown)
            self.rows = truncate_logs(self.out, saved.optimizer.iteration)
        self.resumed_from = self.state.optimizer.iteration

    def open_backends(self, backend, num_workers, threads: int) -> None:
        config, task = self.config, self.config.task
        self.own_backend = not isinstance(backend, EvaluationBackend)
        if self.own_backend:
            kwargs = {} if num_workers is None else {"num_workers": num_workers}
            if self.custom:
                kwargs["policy"] = self.policy
            backend = make_backend(backend, task, config.training_task_kwargs, config.policy_kwargs, threads=threads,
                                   **kwargs)
        self.backend = backend

        def scene_backend(kwargs):
            return make_backend("local", task, kwargs, config.policy_kwargs, threads=threads,
                                policy=self.policy if self.custom else None)

        if config.reference_physics:
            self.reference_backend = backend
        else:  # validation and the final evaluation in the reference physics (the scene of task_kwargs)
            from .tasks import make_task

            self.reference_env = make_task(task, config.task_kwargs)
            self.reference_backend = scene_backend(config.task_kwargs)
        if self.validating:
            # without scenes, the training scene in the reference physics
            scenes = config.validation_scenes or ([] if config.reference_physics else [config.task_kwargs])
            self.checker = Validation(task, config.seed, config.validation, config.validation_every,
                                      scenes, self.env, backend, scene_backend)

    def close(self) -> None:
        if self.checker is not None:
            self.checker.close()
        if self.own_backend and self.backend is not None:
            self.backend.close()
        if self.reference_backend is not None and self.reference_backend is not self.backend:
            self.reference_backend.close()

    # ------------------------------------------------------------------ the loop
    def iterate(self, progress, stop_after) -> TrainResult:
        total, done_here = self.config.iterations, 0
        while self.state.optimizer.iteration < total and (stop_after is None or done_here < stop_after):
            row = self.iteration(self.state.optimizer.iteration)
            self.rows.append(row)
            done_here += 1
            if progress is not None:
                progress(row, total)
        evaluations = self.finish() if self.state.optimizer.iteration >= total else ({}, {}, {})
        s = self.state
        return TrainResult(self.out, self.rows, s.optimizer.mean.copy(), s.best_theta.copy(), float(s.best["return"]),
                           evaluations[0], evaluations[1], self.resumed_from, self.trajectories,
                           s.validated_theta.copy() if self.validating else None, evaluations[2])

    def iteration(self, k: int) -> dict:
        """Iteration k (module docstring): ask, roll out, validate, tell, log, save."""
        config, env, s, opt = self.config, self.env, self.state, self.state.optimizer
        K, score_rule = config.starts, config.score
        t0 = time.perf_counter()
        starts_k = iteration_starts(env, config.seed, k, K)
        prepared = PreparedRows(self.policy, env.dim, config.task)

        def accept(th):
            ok = prepared.centrable(th)
            if ok.any():
                ok[ok] = env.initial_action_within_limits(prepared.population(th[ok]), starts=starts_k)
            return ok

        thetas, redraws, still = opt.ask(accept if config.optimizer.reject_initial_action else None)
        pop = prepared.population(np.vstack([thetas, opt.mean[None]]))
        res = self.backend.evaluate_starts(pop, starts_k, record=k in self.record_iterations)
        if k in self.record_iterations:
            self.trajectories[k] = res.trajectories.obs[-K].copy()
        returns = mean_over_starts(res, K)
        scores = returns if score_rule.is_mean_return else score_rule(res, K)
        n_s = thetas.shape[0]
        if not (np.isfinite(scores).all() and np.isfinite(returns).all()):
            bad = int(np.count_nonzero(~np.isfinite(scores)))
            where = "" if self.out is None else (
                f"; {self.out} still holds its first {k} iterations and resumes from them, but these settings give "
                "the same scores there again: start over in a new (or emptied) directory with other settings")
            raise ScoreOverflowError(
                f"iteration {k}: {bad} of {scores.size} sample scores are not finite (an overflow of the "
                f"returns or of success_bonus {config.success_bonus:g} x successes); nothing of iteration {k} "
                f"was written{where}")
        val = self.checker.score(prepared.population(opt.mean[None])) if self.validating and self.checker.due(k) \
            else None
        val_improved = val is not None and better(val, s.validated)
        if val_improved:
            s.validated = {"iteration": k, **val}
            s.validated_theta = opt.mean.copy()
        samples, mean_res = res.select(slice(0, n_s * K)), res.select(slice(n_s * K, None))
        elite = opt.tell(thetas, scores[:n_s])
        i_best = int(np.argmax(scores[:n_s]))
        improved = scores[i_best] > s.best["return"]
        if improved:
            s.best = {"return": float(scores[i_best]), "iteration": k, "sample": i_best}
            s.best_theta = thetas[i_best].copy()
        wall = time.perf_counter() - t0
        s.elapsed += wall
        row = {
            "iteration": k,
            "mean_return": float(returns[:n_s].mean()),
            "std_return": float(returns[:n_s].std()),
            "min_return": float(returns[:n_s].min()),
            "max_return": float(returns[:n_s].max()),
            "elite_return": float(returns[elite].mean()),
            "success_rate": float(samples.success.mean()),
            "success_depth_rate": float(samples.success_depth.mean()),
            "success_distance_rate": float(samples.success_distance.mean()),
            "mean_policy_return": float(returns[-1]),
            "mean_policy_success": bool(mean_res.success.all()),
            "mean_policy_success_distance": bool(mean_res.success_distance.all()),
            "mean_policy_final_distance": float(mean_res.final_distance.mean()),
            "best_return": s.best["return"],
            "cem_std_mean": opt.spread(),
            "redraws": int(redraws),
            "still_rejected": int(still),
            "clipped_fraction": float(np.mean(samples.clipped_steps > 0)),
            "wall_s": wall,
            "elapsed_s": s.elapsed,
            "mean_policy_success_rate": float(mean_res.success.mean()),
            "validation_success_rate": None if val is None else val["success_rate"],
            "validation_return": None if val is None else val["return"],
        }
        if self.out is not None:
            if improved:
                self.save_policy(s.best_theta, "best.safetensors")
            if val_improved:
                self.save_policy(s.validated_theta, "validated.safetensors")
            append_log(self.out, row)
            save_state(self.out, self.spec.name, s, self.validating)
        return row

    def save_policy(self, theta: np.ndarray, name: str) -> None:
        self.policy.set_params(theta)
        save_policy_file(self.policy, self.out / name)

    def finish(self) -> tuple[dict, dict, dict]:
        """The final evaluation (module docstring), in the reference physics; final.safetensors
        and summary.json."""
        config, s = self.config, self.state
        total, mean = config.iterations, s.optimizer.mean
        prepared = PreparedRows(self.policy, self.env.dim, config.task)
        final_validated = False
        if self.validating:
            val = self.checker.score(prepared.population(mean[None]))  # the final mean is a candidate too
            final_validated = better(val, s.validated)
            if final_validated:
                s.validated = {"iteration": total, **val}
                s.validated_theta = mean.copy()
        members = [mean, s.best_theta] + ([s.validated_theta] if self.validating else [])
        evaluated = prepared.population(np.vstack(members))
        record = -1 in self.record_iterations
        final_eval, best_eval, summary = final_evaluation(self.reference_env, self.reference_backend, evaluated,
                                                          config, record)
        if not config.reference_physics:
            summary["physics"] = {
                "training": config.physics, "training_task_kwargs": config.training_task_kwargs,
                "validated_and_evaluated_in": "reference",
                "note": "the training rollouts ran in the named physics; validation and every evaluation of this "
                        "summary in the reference physics (the scene of task_kwargs)"}
        validated_eval = {}
        if self.validating:
            validated_eval = {**summary["validated_mean"], "validation": {
                "n": config.validation, "every": config.validation_every,
                "scenes": config.validation_scenes or [config.task_kwargs], **s.validated}}
            summary["validated_mean"] = validated_eval
        if record:
            self.trajectories[-1] = summary.pop("_trajectory")
        if self.out is not None:
            self.save_policy(mean, "final.safetensors")
            if final_validated:  # an earlier validated mean was saved when it was found
                self.save_policy(s.validated_theta, "validated.safetensors")
            if config.reference_physics:
                best = {**summary["best_sample"], **s.best}
            else:  # its training score is a figure of the training physics: kept apart from the reference return
                best = {**summary["best_sample"], "iteration": s.best["iteration"], "sample": s.best["sample"],
                        "training_score": s.best["return"], "training_score_physics": config.physics}
            summary = {
                "task": config.task, "seed": config.seed, "iterations": total, "elapsed_s": s.elapsed, **summary,
                "best_sample": best,
                "first_mean_success_iteration": next((r["iteration"] for r in self.rows if r["mean_policy_success"]),
                                                     None),
            }
            write_json(self.out / "summary.json", summary)
        return final_eval, best_eval, validated_eval

