"""Evaluation backends: who runs the rollouts of a CEM population.

    backend.evaluate(thetas (P, n), seed) -> RolloutResult      member order preserved
    backend.evaluate_starts(population, starts (K, ...)) -> RolloutResult of P x K
        episodes, member-major (episode p K + k: member p from start k)

* :class:`LocalBackend` ("local", the default): in-process, one batched closed-loop
  rollout of all P members (ONE population_action call per policy step), optionally
  split over ``threads`` threads (identical numbers).
* :class:`RayBackend` ("ray", optional extra ``pip install es_impedance[ray]``): the
  population is split into contiguous slices over Ray actors; each actor holds its own
  environment and runs a batched rollout of its slice. Member p always draws its initial
  noise from (seed, p), whatever the split, so the numbers equal the local backend's.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InvalidInputError
from ..envs.rollout import Population, RolloutResult, prepare_population, rollout_starts
from .tasks import make_policy, make_task

__all__ = ["EvaluationBackend", "LocalBackend", "RayBackend", "make_backend"]


class EvaluationBackend:
    """Interface: ``evaluate(thetas, seed)`` and ``close()`` (also a context manager)."""

    name = "abstract"

    def evaluate(self, thetas, seed=None) -> RolloutResult:  # pragma: no cover - interface
        raise NotImplementedError

    def evaluate_starts(self, population, starts, record: bool = False) -> RolloutResult:  # pragma: no cover
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _RolloutWorker:
    """One environment and policy template; evaluates slices of a population."""

    def __init__(self, task: str, task_kwargs: dict | None, policy_kwargs: dict | None, policy=None,
                 threads: int = 1) -> None:
        self.task = task
        self.env = make_task(task, task_kwargs)
        self.policy = make_policy(task, 0, policy_kwargs) if policy is None else policy
        self.threads = threads

    def population(self, population) -> Population:
        if isinstance(population, Population):
            return population
        return prepare_population(self.policy, population, self.env.dim, self.task)

    def evaluate(self, thetas, seed, member_offset: int = 0, record: bool = False) -> RolloutResult:
        return self.env.rollout_population(self.population(thetas), None, seed, record=record,
                                           member_offset=member_offset, threads=self.threads)

    def evaluate_starts(self, population, starts, record: bool = False) -> RolloutResult:
        return rollout_starts(self.env, self.population(population), starts, record=record, threads=self.threads)


class LocalBackend(EvaluationBackend):
    """In-process batched rollouts (see the module docstring)."""

    name = "local"

    def __init__(self, task: str, task_kwargs: dict | None = None, policy_kwargs: dict | None = None, *,
                 policy=None, threads: int = 1) -> None:
        self._worker = _RolloutWorker(task, task_kwargs, policy_kwargs, policy, threads)

    @property
    def env(self):
        return self._worker.env

    def evaluate(self, thetas, seed=None, record: bool = False) -> RolloutResult:
        return self._worker.evaluate(thetas, seed, 0, record)

    def evaluate_starts(self, population, starts, record: bool = False) -> RolloutResult:
        return self._worker.evaluate_starts(population, starts, record)


class RayBackend(EvaluationBackend):
    """Rollouts on Ray actors (see the module docstring).

    Args:
        task, task_kwargs, policy_kwargs: as for :func:`~es_impedance.learn.tasks.make_task`.
        num_workers: number of actors (default: the cluster's CPU count, at most 8).
        address: a Ray cluster address; None starts (or joins) a local one.
        ray_init_kwargs: extra arguments of ``ray.init`` when this backend starts Ray.
        wait_s: how long to wait for free CPUs (actors of a closed backend release theirs
            asynchronously) before refusing with InvalidInputError instead of hanging.
    """

    name = "ray"

    def __init__(self, task: str, task_kwargs: dict | None = None, policy_kwargs: dict | None = None, *,
                 num_workers: int | None = None, address: str | None = None,
                 ray_init_kwargs: dict | None = None, wait_s: float = 10.0) -> None:
        try:
            import ray
        except ImportError:
            raise InvalidInputError(
                "backend: 'ray' needs the optional dependency ray (pip install 'es_impedance[ray]')"
            ) from None
        self._ray = ray
        self._started = False
        self.workers = []
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False}
            kwargs.update(ray_init_kwargs or {})
            ray.init(address=address, **kwargs)
            self._started = True
        free = self._free_cpus(num_workers or 1, wait_s)
        if num_workers is None:
            num_workers = max(1, min(8, free))
        if isinstance(num_workers, bool) or not isinstance(num_workers, int) or not 1 <= num_workers <= free:
            self.close()
            raise InvalidInputError(
                f"num_workers: expected an integer in [1, {free}] (the cluster's free CPUs; one actor per CPU), "
                f"got {num_workers!r}"
            )
        actor = ray.remote(num_cpus=1)(_RolloutWorker)
        self.workers = [actor.remote(task, task_kwargs, policy_kwargs) for _ in range(num_workers)]

    def _free_cpus(self, wanted: int, wait_s: float) -> int:
        import time

        deadline = time.monotonic() + wait_s
        while True:
            free = int(self._ray.available_resources().get("CPU", 0))
            if free >= wanted or time.monotonic() >= deadline:
                return free
            time.sleep(0.1)

    def evaluate(self, thetas, seed=None, record: bool = False) -> RolloutResult:
        thetas = np.asarray(thetas, dtype=np.float64)
        if thetas.ndim != 2 or thetas.shape[0] < 1:
            raise InvalidInputError(f"thetas: expected shape (P, n) with P >= 1, got {thetas.shape}")
        slices = [s for s in np.array_split(np.arange(thetas.shape[0]), len(self.workers)) if s.size]
        futures = [
            w.evaluate.remote(thetas[s], seed, int(s[0]), record) for w, s in zip(self.workers, slices)
        ]
        return RolloutResult.concatenate(self._ray.get(futures))

    def evaluate_starts(self, population, starts, record: bool = False) -> RolloutResult:
        thetas = population.thetas if isinstance(population, Population) else np.asarray(population, dtype=np.float64)
        if thetas.ndim != 2 or thetas.shape[0] < 1:
            raise InvalidInputError(f"thetas: expected shape (P, n) with P >= 1, got {thetas.shape}")
        slices = [s for s in np.array_split(np.arange(thetas.shape[0]), len(self.workers)) if s.size]
        futures = [w.evaluate_starts.remote(thetas[s], starts, record) for w, s in zip(self.workers, slices)]
        return RolloutResult.concatenate(self._ray.get(futures))

    def close(self) -> None:
        for w in getattr(self, "workers", []):
            self._ray.kill(w)
        self.workers = []
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False


def make_backend(name: str, task: str, task_kwargs: dict | None = None, policy_kwargs: dict | None = None,
                 **kwargs) -> EvaluationBackend:
    """"local" -> LocalBackend, "ray" -> RayBackend(**kwargs)."""
    check_backend_args(name, kwargs.get("num_workers"))
    if name == "local":
        return LocalBackend(task, task_kwargs, policy_kwargs, policy=kwargs.get("policy"), threads=kwargs.get("threads", 1))
    kwargs.pop("threads", None)
    if kwargs.pop("policy", None) is not None:
        raise InvalidInputError("policy: a custom policy family runs on the local backend only")
    return RayBackend(task, task_kwargs, policy_kwargs, **kwargs)


def check_backend_args(name, num_workers=None) -> None:
    """Validate a backend name and worker count without starting anything."""
    if name not in ("local", "ray"):
        raise InvalidInputError(f"backend: expected 'local' or 'ray', got {name!r}")
    if name == "local" and num_workers not in (None, 1):
        raise InvalidInputError("num_workers: the local backend runs in-process (one batched rollout); use backend='ray'")
    if num_workers is not None and (isinstance(num_workers, bool) or not isinstance(num_workers, (int, np.integer))
                                    or num_workers < 1):
        raise InvalidInputError(f"num_workers: expected an integer >= 1, got {num_workers!r}")
