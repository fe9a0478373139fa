"""Training of an energy-shaping policy on a task by a registered optimiser (CEM by default),
with logs and resumable state.

    result = train("runs/block_s0", task="block2d", seed=0, iterations=100)
    result = train("runs/block_r0", task="block2d", optimizer="random_search")   # a plugin

Each iteration k (0-based), with the optimiser ``opt`` (:mod:`es_impedance.learn.optimizers`):

0. draw the iteration's K starts from the task's start distribution (``starts`` = K;
   the task's ``start``/``start_noise`` or ``initial_joint_noise``) with the generator
   SeedSequence([seed, k]): the same K starts for every sample (common random numbers);
   K = 1 without noise is the nominal start (the paper's setting);
1. ``opt.ask``: N_s samples; with ``reject_initial_action`` a sample whose law at any of the
   K initial states exceeds the actuator limits (block: |u_i(x0)| > 5 N; peg: a joint torque
   outside its range) is redrawn, and so is a sample of a biased potential whose minimum
   cannot be located (:class:`~es_impedance.exceptions.MinimumError`: it could not be
   centred, so it is never rolled out; counted in the log's ``redraws``);
2. prepare the population once (validated, centred) and roll out the N_s samples AND the
   current mean ``opt.mean`` on the K starts in one batched call of (N_s + 1) K episodes
   (the mean's episodes are the learning-curve point "mean policy"); a sample's score is its
   mean return over the K starts (``start_score``/``success_bonus``: the worst start's, a
   bonus per successful episode, or the number of successful starts first,
   :mod:`~es_impedance.learn.scores`);
3. with ``validation`` = V > 0 (every ``validation_every``-th iteration), score the current
   mean (the one the samples were drawn around) on V validation starts per validation
   scene and keep the best mean so far (:mod:`~es_impedance.learn.validation`); then
   ``opt.tell`` the scores and track the best sample so far;
4. append one row to ``log.csv`` and ``log.jsonl``, then atomically rewrite the state.

``physics`` (a name of the task's physics variants, the peg's "fast"): steps 0-2 roll out
in that physics (``TrainConfig.training_task_kwargs``), validation (step 3) and everything
below in the reference physics of ``task_kwargs``, so the deliverable is chosen and reported
there.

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

The run directory (its files, atomic writes, resumable state, lock) is
:mod:`es_impedance.learn.run_dir`, its log :mod:`es_impedance.learn.run_log`, what defines
a run :mod:`es_impedance.learn.run_config`: every file is replaced atomically, the resumable
state is one file, an interrupted run resumes or is refused with a message, never silently
continued with another configuration.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .._validation import integer_at_least
from ..envs.registration import REFERENCE_PHYSICS
from ..exceptions import InvalidInputError
from .backends import EvaluationBackend, check_backend_args
from .run_config import MAX_SCORE_BONUS, TrainConfig, run_config
from .run_dir import atomic_write, preflight, prepare_run_dir, read_state, saved_iteration, unlock_run
from .run_log import LOG_FIELDS, read_log
from .run_loop import ScoreOverflowError, TrainingRun, TrainResult, iteration_starts
from .tasks import make_policy, make_task

__all__ = ["LOG_FIELDS", "MAX_SCORE_BONUS", "ScoreOverflowError", "TrainConfig", "TrainResult", "check_train_args",
           "iteration_starts", "read_log", "read_state", "saved_iteration", "train"]


def train(
    out,
    task: str = "block2d",
    seed: int = 0,
    iterations: int | None = None,
    *,
    optimizer=None,
    cem=None,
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
    physics: str = REFERENCE_PHYSICS,
) -> TrainResult:
    """Train (or resume) a run in directory ``out`` (see the module docstring).

    Args:
        out: run directory (created if missing).
        task: a registered task ("block2d", "peg", ...). seed: seeds the policy
            initialisation, the optimiser's draws and the evaluation seeds.
        iterations: total iterations (overrides the optimiser settings' ``iterations``).
        optimizer: a registered optimiser's name (its default settings for the task: CEM's are
            the paper's with the task's initial std,
            :func:`~es_impedance.learn.tasks.default_init_std`) or its settings (a
            :class:`~es_impedance.learn.optimizers.cem.CEMConfig`, ...); default "cem".
        cem: a CEMConfig: the same as ``optimizer=cem`` (kept for existing callers).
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
            ``out=None``. init_mean: initial mean (default: the template's parameters).
            frozen: bool mask (n,) of parameters kept at their initial value.
            record_iterations: iterations whose mean-policy observations are returned in
            ``TrainResult.trajectories`` (k -> (T + 1, obs_dim); -1: the final mean on its
            first nominal start).
        validation: V > 0 also scores the mean of every ``validation_every``-th iteration
            (and the final one) on V validation starts per scene (the same every time, drawn
            apart from the training and the fresh evaluation starts) and keeps the best (most
            insertions, then highest mean return) as ``validated.safetensors``
            (:mod:`~es_impedance.learn.validation`). validation_scenes: task_kwargs of the
            scenes to validate in (default: the training scene).
        init_from: a policy file of the task's architecture whose parameters are the initial
            mean (a warm start, e.g. to fine-tune a trained or a distilled policy); a run
            directory keeps a copy (init.safetensors) and its SHA-256 in run.json, so resuming
            needs the same file.
        start_score, success_bonus: a sample's score from its K episodes: "mean" (default)
            or "worst" over the starts of return + success_bonus * success, or "successes"
            (success_bonus per successful start + the worst return)
            (:mod:`~es_impedance.learn.scores`). The log's return columns stay mean returns;
            ``best_return`` and ``best.safetensors`` follow the score.
        physics: the physics of the training rollouts, a name of the task's physics variants
            ("reference", default: the scene of ``task_kwargs``; the peg also "fast",
            :data:`~es_impedance.envs.peg_scene.PHYSICS`). With another than the reference,
            validation (the training scene's validation included) and the final evaluation
            (summary.json, every reported figure) run in the reference physics, the scene of
            ``task_kwargs``: the deliverable is chosen and reported there.
    """
    config, init_policy, init_bytes = run_config(task, seed, iterations, optimizer, cem, task_kwargs, policy_kwargs,
                                                 starts, validation, validation_every, validation_scenes, init_from,
                                                 init_mean, start_score, success_bonus, physics)
    threads = integer_at_least(threads, "threads", 1, "rollout threads")  # before anything is written
    custom = policy is not None or init_mean is not None or frozen is not None
    if custom and out is not None:
        raise InvalidInputError("out: a custom policy, init_mean or frozen mask trains in memory only (out=None): "
                                "run.json cannot rebuild it to resume")
    if out is not None:
        out = preflight(out, config, backend, num_workers)
        out.mkdir(parents=True, exist_ok=True)
        prepare_run_dir(out, config)  # takes the directory's lock
    elif not isinstance(backend, EvaluationBackend):
        check_backend_args(backend, num_workers)
    try:
        if init_bytes is not None:
            atomic_write(out / "init.safetensors", init_bytes)
        if policy is None:
            policy = make_policy(task, config.seed, config.policy_kwargs)
        if init_policy is not None:
            init_mean = init_policy.get_params()
        mean0 = policy.get_params() if init_mean is None else np.array(init_mean, dtype=np.float64)
        run = TrainingRun(out, config, policy, make_task(task, config.training_task_kwargs), custom, record_iterations)
        run.resume_or_start(mean0, frozen)
        run.open_backends(backend, num_workers, threads)
        try:
            return run.iterate(progress, stop_after)
        finally:
            run.close()
    finally:
        if out is not None:
            unlock_run(out)


def check_train_args(out, task: str = "block2d", seed: int = 0, iterations: int | None = None, *,
                     optimizer=None, cem=None, task_kwargs: dict | None = None, policy_kwargs: dict | None = None,
                     starts: int = 1, validation: int = 0, validation_every: int = 1,
                     validation_scenes: list | None = None, init_from=None, start_score: str = "mean",
                     success_bonus: float = 0.0, physics: str = REFERENCE_PHYSICS,
                     backend: str | EvaluationBackend = "local",
                     num_workers: int | None = None, threads: int = 1, **_writes_nothing) -> TrainConfig:
    """Check :func:`train`'s arguments for a run in ``out`` as train does before it writes
    anything (the settings, the backend, the rollout threads, the directory), without
    writing anything; raises InvalidInputError, else returns the run's TrainConfig. The
    other train arguments (progress, ...) are accepted and not looked at."""
    integer_at_least(threads, "threads", 1, "rollout threads")
    config, _, _ = run_config(task, seed, iterations, optimizer, cem, task_kwargs, policy_kwargs, starts, validation,
                              validation_every, validation_scenes, init_from, None, start_score, success_bonus,
                              physics)
    if out is not None:
        preflight(out, config, backend, num_workers)
    elif not isinstance(backend, EvaluationBackend):
        check_backend_args(backend, num_workers)
    return config
