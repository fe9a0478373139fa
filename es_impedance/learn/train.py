"""CEM training of an energy-shaping policy on a task, with logs and resumable state.

    result = train("runs/block_s0", task="block2d", seed=0, iterations=100)

Each iteration k (0-based):

0. draw the iteration's K starts from the task's start distribution (``starts`` = K;
   the task's ``start``/``start_noise`` or ``initial_joint_noise``) with the generator
   SeedSequence([seed, k]): the same K starts for every sample (common random numbers);
   K = 1 without noise is the nominal start (the paper's setting);
1. draw N_s samples from the CEM Gaussian; with ``reject_initial_action`` a sample whose
   law at any of the K initial states exceeds the actuator limits (block: |u_i(x0)| > 5 N;
   peg: a joint torque outside its range) is redrawn, and so is a sample of a biased
   potential whose minimum cannot be located (:class:`~es_impedance.exceptions.MinimumError`:
   it could not be centred, so it is never rolled out; counted in the log's ``redraws``);
2. prepare the population once (validated, centred) and roll out the N_s samples AND the
   current mean on the K starts in one batched call of (N_s + 1) K episodes (the mean's
   episodes are the learning-curve point "mean policy"); a sample's score is its mean
   return over the K starts (``start_score``/``success_bonus``: the worst start's, a bonus
   per successful episode, or the number of successful starts first,
   :mod:`~es_impedance.learn.scores`);
3. with ``validation`` = V > 0 (every ``validation_every``-th iteration), score the current
   mean (the one the samples were drawn around) on V validation starts per validation
   scene and keep the best mean so far (:mod:`~es_impedance.learn.validation`); then
   update the CEM from the scores and track the best sample so far;
4. append one row to ``log.csv`` and ``log.jsonl``, then atomically rewrite the state.

At the end the final mean (a validation candidate too), the best sample and the validated
mean are evaluated on the nominal start(s) and on fresh starts drawn from the distribution
with a generator no iteration and no validation uses
(:func:`~es_impedance.learn.validation.final_evaluation`; summary.json, every checkpoint).
The deliverable is ``validated.safetensors`` when the run validates (the CEM mean keeps
moving under a std floor, and the last one is a draw of that walk), else
``final.safetensors``; both are honest on the fresh starts. ``best.safetensors`` is the best
single sample on its own iteration's starts.

``out=None`` trains in memory (no files, no resume): the baselines' loop
(:func:`~es_impedance.learn.baselines.run_cem`) with any population policy family.

The run directory (its files, atomic writes, resumable state, log and lock) is
:mod:`es_impedance.learn.run_dir`: every file is replaced atomically, the resumable state
is one file, an interrupted run resumes or is refused with a message, never silently
continued with another configuration.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .._validation import integer_at_least
from ..exceptions import InvalidInputError, MinimumError
from ..envs.rollout import Population, mean_over_starts, prepare_population
from .backends import EvaluationBackend, check_backend_args, make_backend
from .cem import CEM, CEMConfig
from .run_dir import (
    LOG_FIELDS,
    _append_log,
    _atomic_write,
    _check_or_write_run,
    _load_state,
    _preflight,
    _save_policy,
    _save_state,
    _truncate_logs,
    _unlock_run,
    _write_json,
    read_log,
    read_state,
    saved_iteration,
)
from .scores import StartScore
from .tasks import default_init_std, make_policy, make_task, make_task_config, task_names
from .validation import Validation, better, final_evaluation

__all__ = ["TrainConfig", "TrainResult", "train", "LOG_FIELDS", "read_log", "read_state", "saved_iteration",
           "MAX_SCORE_BONUS", "ScoreOverflowError"]

#: the most success_bonus x starts may be: larger scores lose the returns to rounding (1e12 + a
#: return keeps it to about 1e-4) and, near 1e308, overflow to inf
MAX_SCORE_BONUS = 1e12


class ScoreOverflowError(InvalidInputError):
    """An iteration's sample scores are not finite (an overflow): the run stops before it
    writes that iteration, so its directory still holds the last good one."""



@dataclass(frozen=True)
class TrainConfig:
    """What defines a run (stored in run.json; a resumed run must match, except
    ``cem.iterations`` which may grow)."""

    task: str = "block2d"
    seed: int = 0
    cem: CEMConfig = field(default_factory=CEMConfig)
    task_kwargs: dict = field(default_factory=dict)
    policy_kwargs: dict = field(default_factory=dict)
    starts: int = 1
    validation: int = 0
    validation_every: int = 1
    validation_scenes: list = field(default_factory=list)
    init_sha256: str | None = None
    start_score: str = "mean"
    success_bonus: float = 0.0

    def __post_init__(self) -> None:
        for name, minimum, what in (("starts", 1, "starts per sample and iteration"),
                                    ("validation", 0, "validation starts of the CEM mean"),
                                    ("validation_every", 1, "iterations between validations")):
            object.__setattr__(self, name, integer_at_least(getattr(self, name), name, minimum, what))
        scenes = self.validation_scenes
        if not isinstance(scenes, (list, tuple)) or not all(isinstance(d, dict) for d in scenes):
            raise InvalidInputError(f"validation_scenes: expected a list of task_kwargs dicts, got {scenes!r}")
        for d in scenes:
            make_task_config(self.task, d)  # every field and value of each scene
        object.__setattr__(self, "validation_scenes", json.loads(json.dumps([dict(d) for d in scenes])))
        if self.task not in task_names():
            raise InvalidInputError(f"task: expected one of {task_names()}, got {self.task!r}")
        object.__setattr__(self, "seed", integer_at_least(self.seed, "seed", 0))
        object.__setattr__(self, "success_bonus", self.score.success_bonus)
        if self.success_bonus * self.starts > MAX_SCORE_BONUS:
            raise InvalidInputError(
                f"success_bonus: {self.success_bonus:g} x {self.starts} starts = {self.success_bonus * self.starts:g} "
                f"exceeds {MAX_SCORE_BONUS:g}: scores that large overflow float64 or lose the returns to rounding "
                f"(the ranking by return is gone); use a bonus of at most {MAX_SCORE_BONUS / self.starts:g}")
        if not isinstance(self.cem, CEMConfig):
            raise InvalidInputError(f"cem: expected a CEMConfig, got {type(self.cem).__name__}")
        for name in ("task_kwargs", "policy_kwargs"):
            value = getattr(self, name)
            if not isinstance(value, dict):
                raise InvalidInputError(f"{name}: expected a dict, got {type(value).__name__}")
            try:
                object.__setattr__(self, name, json.loads(json.dumps(value)))
            except (TypeError, ValueError):
                raise InvalidInputError(f"{name}: expected JSON-serialisable values, got {value!r}") from None

    @property
    def score(self) -> StartScore:
        """How a sample's K episodes make its CEM score (:mod:`~es_impedance.learn.scores`)."""
        return StartScore(self.start_score, self.success_bonus)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["cem"] = self.cem.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        d = dict(d)
        d["cem"] = CEMConfig.from_dict(d["cem"])
        return cls(**d)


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


def train(
    out,
    task: str = "block2d",
    seed: int = 0,
    iterations: int | None = None,
    *,
    cem: CEMConfig | None = None,
    task_kwargs: dict | None = None,
    policy_kwargs: dict | None = None,
    backend: str | EvaluationBackend = "local",
    num_workers: int | None = None,
    progress: Callable[[dict, int], None] | None = None,
    stop_after: int | None = None,
    starts: int = 1,
    threads: int = 1,
    policy=None,
    init_mean=None,
    frozen=None,
    record_iterations: tuple = (),
    validation: int = 0,
    validation_every: int = 1,
    validation_scenes: list | None = None,
    init_from=None,
    start_score: str = "mean",
    success_bonus: float = 0.0,
) -> TrainResult:
    """Train (or resume) a CEM run in directory ``out`` (see the module docstring).

    Args:
        out: run directory (created if missing).
        task: "block2d" or "peg". seed: seeds the policy initialisation, the CEM draws
            and the evaluation seeds.
        iterations: total iterations (overrides ``cem.iterations``).
        cem: :class:`CEMConfig`; default: the paper's settings with the task's default
            initial std (:func:`~es_impedance.learn.tasks.default_init_std`).
        task_kwargs: fields of the task's config. policy_kwargs: ESPolicy arguments.
        backend: "local", "ray" or an :class:`EvaluationBackend` instance.
        num_workers: Ray actors (backend "ray").
        progress: called after every iteration with (row, total iterations).
        stop_after: stop (resumably) after this many iterations in this call (for tests
            and for time-sliced runs).
        starts: K, starts per sample and iteration (module docstring; 1 = the paper).
        threads: rollout threads of the local backend (identical numbers for any value).
        policy: a policy template of another family (anything with the population
            interface, e.g. the NF baseline) instead of the task's ESPolicy; only with
            ``out=None``. init_mean: initial CEM mean (default: the template's
            parameters). frozen: bool mask (n,) of parameters kept at their initial value
            (CEM std 0). record_iterations: iterations whose mean-policy observations are
            returned in ``TrainResult.trajectories`` (k -> (T + 1, obs_dim); -1: the final
            mean on its first nominal start).
        validation: V > 0 also scores the CEM mean of every ``validation_every``-th iteration
            (and the final one) on V validation starts per scene (the same every time, drawn
            apart from the training and the fresh evaluation starts) and keeps the best (most
            insertions, then highest mean return) as ``validated.safetensors``
            (:mod:`~es_impedance.learn.validation`). validation_scenes: task_kwargs of the
            scenes to validate in (default: the training scene).
        init_from: a policy file of the task's architecture whose parameters are the initial
            CEM mean (a warm start, e.g. to fine-tune a trained or a distilled policy); a run
            directory keeps a copy (init.safetensors) and its SHA-256 in run.json, so resuming
            needs the same file.
        start_score, success_bonus: a sample's score from its K episodes: "mean" (default)
            or "worst" over the starts of return + success_bonus * success, or "successes"
            (success_bonus per successful start + the worst return)
            (:mod:`~es_impedance.learn.scores`). The log's return columns stay mean returns;
            ``best_return`` and ``best.safetensors`` follow the score.
    """
    config, init_policy, init_bytes = _run_config(task, seed, iterations, cem, task_kwargs, policy_kwargs, starts,
                                                  validation, validation_every, validation_scenes, init_from,
                                                  init_mean, start_score, success_bonus)
    threads = integer_at_least(threads, "threads", 1, "rollout threads")  # before anything is written
    cem_cfg = config.cem
    custom = policy is not None or init_mean is not None or frozen is not None
    if custom and out is not None:
        raise InvalidInputError("out: a custom policy, init_mean or frozen mask trains in memory only (out=None): "
                                "run.json cannot rebuild it to resume")
    if out is not None:
        out = _preflight(out, config, backend, num_workers)
        out.mkdir(parents=True, exist_ok=True)
        _check_or_write_run(out, config)
        if init_bytes is not None:
            _atomic_write(out / "init.safetensors", init_bytes)
    elif not isinstance(backend, EvaluationBackend):
        check_backend_args(backend, num_workers)

    if policy is None:
        policy = make_policy(task, config.seed, config.policy_kwargs)
    env = make_task(task, config.task_kwargs)
    if init_policy is not None:
        init_mean = init_policy.get_params()
    mean0 = policy.get_params() if init_mean is None else np.array(init_mean, dtype=np.float64)
    state = None if out is None else _load_state(out, policy.num_params)
    if state is None:
        algo = CEM(mean0, cem_cfg, np.random.default_rng(np.random.SeedSequence([config.seed, 0xCE])))
        if frozen is not None:
            frozen = np.asarray(frozen, dtype=bool)
            if frozen.shape != mean0.shape:
                raise InvalidInputError(f"frozen: expected a bool mask of shape {mean0.shape}, got {frozen.shape}")
            algo.std[frozen] = 0.0
        best = {"return": -math.inf, "iteration": None, "sample": None}
        best_theta = mean0.copy()
        validated = Validation.none()
        validated_theta = mean0.copy()
        elapsed = 0.0
        rows: list[dict] = []
        if out is not None:
            _truncate_logs(out, 0)
    else:
        algo, best, best_theta, elapsed, validated, validated_theta = state
        algo.config = cem_cfg
        rows = _truncate_logs(out, algo.iteration)
    resumed_from = algo.iteration
    K = config.starts
    trajectories: dict = {}
    validating = config.validation > 0

    own_backend = not isinstance(backend, EvaluationBackend)
    if own_backend:
        kwargs = {} if num_workers is None else {"num_workers": num_workers}
        if custom:
            kwargs["policy"] = policy
        backend = make_backend(backend, task, config.task_kwargs, config.policy_kwargs, threads=threads, **kwargs)
    checker = None
    try:
        if validating:
            def scene_backend(kwargs):
                return make_backend("local", task, kwargs, config.policy_kwargs, threads=threads,
                                    policy=policy if custom else None)
            checker = Validation(task, config.seed, config.validation, config.validation_every,
                                 config.validation_scenes, env, backend, scene_backend)
        total = cem_cfg.iterations
        done_here = 0
        score_rule = config.score
        while algo.iteration < total and (stop_after is None or done_here < stop_after):
            k = algo.iteration
            t0 = time.perf_counter()
            starts_k = iteration_starts(env, config.seed, k, K)
            prepared = _PreparedRows(policy, env.dim, task)

            def accept(th):
                ok = prepared.centrable(th)
                if ok.any():
                    ok[ok] = env.initial_action_within_limits(prepared.population(th[ok]), starts=starts_k)
                return ok

            thetas, redraws, still = algo.ask(accept if cem_cfg.reject_initial_action else None)
            pop = prepared.population(np.vstack([thetas, algo.mean[None]]))
            res = backend.evaluate_starts(pop, starts_k, record=k in record_iterations)
            if k in record_iterations:
                trajectories[k] = res.trajectories.obs[-K].copy()
            returns = mean_over_starts(res, K)
            scores = returns if score_rule.is_mean_return else score_rule(res, K)
            n_s = thetas.shape[0]
            if not (np.isfinite(scores).all() and np.isfinite(returns).all()):
                bad = int(np.count_nonzero(~np.isfinite(scores)))
                where = "" if out is None else (
                    f"; {out} still holds its first {k} iterations and resumes from them, but these settings give "
                    "the same scores there again: start over in a new (or emptied) directory with other settings")
                raise ScoreOverflowError(
                    f"iteration {k}: {bad} of {scores.size} sample scores are not finite (an overflow of the "
                    f"returns or of success_bonus {config.success_bonus:g} x successes); nothing of iteration {k} "
                    f"was written{where}")
            val = checker.score(prepared.population(algo.mean[None])) if validating and checker.due(k) else None
            val_improved = val is not None and better(val, validated)
            if val_improved:
                validated = {"iteration": k, **val}
                validated_theta = algo.mean.copy()
            samples, mean_res = res.select(slice(0, n_s * K)), res.select(slice(n_s * K, None))
            elite = algo.tell(thetas, scores[:n_s])
            if frozen is not None:
                algo.std[frozen] = 0.0  # frozen stays frozen under a std floor too
            i_best = int(np.argmax(scores[:n_s]))
            improved = scores[i_best] > best["return"]
            if improved:
                best = {"return": float(scores[i_best]), "iteration": k, "sample": i_best}
                best_theta = thetas[i_best].copy()
            wall = time.perf_counter() - t0
            elapsed += wall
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
                "best_return": best["return"],
                "cem_std_mean": float(algo.std.mean()),
                "redraws": int(redraws),
                "still_rejected": int(still),
                "clipped_fraction": float(np.mean(samples.clipped_steps > 0)),
                "wall_s": wall,
                "elapsed_s": elapsed,
                "mean_policy_success_rate": float(mean_res.success.mean()),
                "validation_success_rate": None if val is None else val["success_rate"],
                "validation_return": None if val is None else val["return"],
            }
            if out is not None:
                if improved:
                    policy.set_params(best_theta)
                    _save_policy(policy, out / "best.safetensors")
                if val_improved:
                    policy.set_params(validated_theta)
                    _save_policy(policy, out / "validated.safetensors")
                _append_log(out, row)
                _save_state(out, algo, best, best_theta, elapsed, validated if validating else None,
                            validated_theta)
            rows.append(row)
            done_here += 1
            if progress is not None:
                progress(row, total)

        final_eval = best_eval = validated_eval = {}
        if algo.iteration >= total:
            prepared = _PreparedRows(policy, env.dim, task)
            final_validated = False
            if validating:
                val = checker.score(prepared.population(algo.mean[None]))  # the final mean is a candidate too
                final_validated = better(val, validated)
                if final_validated:
                    validated = {"iteration": total, **val}
                    validated_theta = algo.mean.copy()
            members = [algo.mean, best_theta] + ([validated_theta] if validating else [])
            evaluated = prepared.population(np.vstack(members))
            final_eval, best_eval, summary = final_evaluation(env, backend, evaluated, config, -1 in record_iterations)
            if validating:
                validated_eval = {**summary["validated_mean"], "validation": {
                    "n": config.validation, "every": config.validation_every,
                    "scenes": config.validation_scenes or [config.task_kwargs], **validated}}
                summary["validated_mean"] = validated_eval
            if -1 in record_iterations:
                trajectories[-1] = summary.pop("_trajectory")
            if out is not None:
                policy.set_params(algo.mean)
                _save_policy(policy, out / "final.safetensors")
                if final_validated:  # an earlier validated mean was saved when it was found
                    policy.set_params(validated_theta)
                    _save_policy(policy, out / "validated.safetensors")
                summary = {
                    "task": task, "seed": config.seed, "iterations": total, "elapsed_s": elapsed, **summary,
                    "best_sample": {**summary["best_sample"], **best},
                    "first_mean_success_iteration": next((r["iteration"] for r in rows if r["mean_policy_success"]), None),
                }
                _write_json(out / "summary.json", summary)
    finally:
        if checker is not None:
            checker.close()
        if own_backend:
            backend.close()
        if out is not None:
            _unlock_run(out)
    return TrainResult(out, rows, algo.mean.copy(), best_theta.copy(), float(best["return"]), final_eval, best_eval,
                       resumed_from, trajectories, validated_theta.copy() if validating else None,
                       validated_eval)


def _run_config(task, seed, iterations, cem, task_kwargs, policy_kwargs, starts, validation, validation_every,
                validation_scenes, init_from, init_mean, start_score, success_bonus):
    """(TrainConfig, init policy or None, init file bytes or None) of :func:`train`'s
    arguments, every one checked; writes nothing."""
    if task not in task_names():
        raise InvalidInputError(f"task: expected one of {task_names()}, got {task!r}")
    cem_cfg = cem if cem is not None else CEMConfig(init_std=default_init_std(task))
    if iterations is not None:
        cem_cfg = CEMConfig(**{**cem_cfg.to_dict(), "iterations": iterations})
    if init_from is not None and init_mean is not None:
        raise InvalidInputError("init_from: give either init_from (a policy file) or init_mean, not both")
    init_policy, init_bytes = (None, None) if init_from is None else _read_init(init_from, task, seed, policy_kwargs)
    config = TrainConfig(task, seed, cem_cfg, dict(task_kwargs or {}), dict(policy_kwargs or {}), starts, validation,
                         validation_every, list(validation_scenes or []),
                         None if init_bytes is None else hashlib.sha256(init_bytes).hexdigest(), start_score,
                         success_bonus)
    return config, init_policy, init_bytes


def check_train_args(out, task: str = "block2d", seed: int = 0, iterations: int | None = None, *,
                     cem: CEMConfig | None = None, task_kwargs: dict | None = None, policy_kwargs: dict | None = None,
                     starts: int = 1, validation: int = 0, validation_every: int = 1,
                     validation_scenes: list | None = None, init_from=None, start_score: str = "mean",
                     success_bonus: float = 0.0, backend: str | EvaluationBackend = "local",
                     num_workers: int | None = None, threads: int = 1, **_writes_nothing) -> None:
    """Check :func:`train`'s arguments for a run in ``out`` as train does before it writes
    anything (the settings, the backend, the rollout threads, the directory), without
    writing anything; raises InvalidInputError. The other train arguments (progress, ...)
    are accepted and not looked at."""
    integer_at_least(threads, "threads", 1, "rollout threads")
    config, _, _ = _run_config(task, seed, iterations, cem, task_kwargs, policy_kwargs, starts, validation,
                               validation_every, validation_scenes, init_from, None, start_score, success_bonus)
    if out is not None:
        _preflight(out, config, backend, num_workers)
    elif not isinstance(backend, EvaluationBackend):
        check_backend_args(backend, num_workers)


def _read_init(path, task: str, seed: int, policy_kwargs: dict | None):
    """(policy, file bytes) of a warm-start policy file; refused unless its architecture is
    the task's (with ``policy_kwargs``)."""
    from ..policy.files import load_policy

    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"init_from: expected a policy file path, got {path!r}")
    pol = load_policy(path)  # PolicyFileError names what is wrong with the file
    want = make_policy(task, seed, policy_kwargs).config()
    if pol.config() != want:
        diff = sorted(k for k in set(want) | set(pol.config()) if want.get(k) != pol.config().get(k))
        raise InvalidInputError(f"init_from: {path} is not a policy of the {task} task's architecture (differs in "
                                f"{diff}: file {[pol.config().get(k) for k in diff]}, task {[want.get(k) for k in diff]})")
    return pol, Path(path).read_bytes()


def iteration_starts(env, seed: int, k: int, K: int) -> np.ndarray:
    """The K starts of iteration k (common to all samples): ``env.draw_starts`` with the
    generator SeedSequence([seed, k]); K = 1 without noise is the nominal start."""
    return env.draw_starts(np.random.default_rng(np.random.SeedSequence([seed, k])), K)


class _PreparedRows:
    """Prepare (validate, centre) candidate rows once per iteration: the rejection test
    and the rollout share the prepared rows (looked up by their bytes)."""

    def __init__(self, policy, dim: int, task: str) -> None:
        self.policy, self.dim, self.task = policy, dim, task
        self.offsets: dict[bytes, np.ndarray] = {}
        self.uncentrable = 0  # rows whose minimum could not be located (MinimumError)

    def __call__(self, thetas) -> Population:
        pop = prepare_population(self.policy, thetas, self.dim, self.task)
        for th, off in zip(pop.thetas, pop.offsets):
            self.offsets[th.tobytes()] = off
        return pop

    def centrable(self, thetas) -> np.ndarray:
        """(k,) bool: which rows could be prepared (the others' minimum could not be
        located: MinimumError); the prepared rows are kept for the rollout."""
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
        try:
            self(thetas)
            return np.ones(thetas.shape[0], dtype=bool)
        except MinimumError:
            ok = np.zeros(thetas.shape[0], dtype=bool)
            for i, th in enumerate(thetas):
                try:
                    self(th[None])
                    ok[i] = True
                except MinimumError:
                    self.uncentrable += 1
            return ok

    def population(self, thetas) -> Population:
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
        missing = [i for i, th in enumerate(thetas) if th.tobytes() not in self.offsets]
        if missing:
            self(thetas[missing])
        offsets = np.stack([self.offsets[th.tobytes()] for th in thetas])
        return Population(self.policy, thetas, offsets)
