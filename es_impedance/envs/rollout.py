"""One closed-loop rollout driver for the insertion tasks: a prepared population, task
hooks, optional threads.

    pop = prepare_population(policy, thetas, env.dim, "peg")   # validated and centred ONCE
    res = run_episodes(env, pop, starts, threads=2)             # E = len(starts) episodes

Episode e runs member e of the population from ``starts[e]`` (a task start: block (x, y)
in m, peg (nq,) joints in rad). All E episodes advance in lockstep, with ONE compiled
policy call per policy step for the whole batch (:meth:`Population.action`: no
re-validation per step). :func:`rollout_starts` scores P members on the same K starts
(common random numbers), one batch of P x K episodes.

Task hooks (the only task-specific code; :class:`~es_impedance.envs.task.Task`):
``env.dim``, ``env.horizon``, ``env.check_starts(starts)`` and
``env.episode_batch(starts, slot, record)`` returning an object with

    observe() -> (x (E, dim), v (E, dim))    the policy's inputs now
    step(U (E, dim))                         one policy step of physics with forces U
    finish(record) -> RolloutResult           criteria, returns, optional trajectories

``slot`` names the worker (its MjData pool and scratch): threads never share MjData.

Threads: with ``threads = k > 1`` the episodes are split into k contiguous chunks, each
run by its own thread with its own MjData (MuJoCo releases the GIL in ``mj_step``, the
compiled kernels are ``nogil``; the peg's physics steps run inside one compiled ``nogil``
call per policy step, :mod:`~es_impedance.envs.member_sims`). Every episode's numbers are computed member-wise (no
reduction across the batch), so the result equals the serial one exactly (tested).
Episode e also equals the episode a single environment runs through ``reset()`` /
``step()`` with the same parameters (same physics calls in the same order; tested to
1e-10 relative).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidInputError

__all__ = [
    "Population", "RolloutResult", "Trajectories", "check_population", "mean_over_starts", "prepare_population",
    "rollout_starts", "run_episodes",
]


@dataclass(frozen=True)
class Trajectories:
    """Recorded episodes (only when asked for: ``record=True``).

    obs: (P, T + 1, obs_dim) observations [x, xdot] from the reset to the last step.
    actions: (P, T, dim) the policy's force u (N) before any actuator clipping.
    rewards: (P, T).
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray


@dataclass(frozen=True)
class RolloutResult:
    """Per-member outcome of a batched rollout (P members, horizon T policy steps).

    returns: (P,) undiscounted episode returns.
    success: (P,) bool, the task's default criterion (see the task's docstring).
    success_depth: (P,) bool, max insertion depth >= the task's depth threshold (paper).
    success_distance: (P,) bool, the authors' code criterion (block: min_t |e| < 0.025 m;
        peg: min_t of the x-y error < 0.004 m).
    final_error: (P, dim) position error e at the end (m).
    final_distance: (P,) |e| at the end (m). min_distance: (P,) min over the episode (m).
    max_depth: (P,) largest insertion depth reached (m). final_depth: (P,) at the end (m).
    clipped_steps: (P,) number of policy steps where an actuator limit clipped the command.
    initial_action: (P, dim) u at the initial state (N).
    trajectories: recorded episodes or None.
    """

    returns: np.ndarray
    success: np.ndarray
    success_depth: np.ndarray
    success_distance: np.ndarray
    final_error: np.ndarray
    final_distance: np.ndarray
    min_distance: np.ndarray
    max_depth: np.ndarray
    final_depth: np.ndarray
    clipped_steps: np.ndarray
    initial_action: np.ndarray
    trajectories: Trajectories | None = None

    @property
    def size(self) -> int:
        return int(self.returns.shape[0])

    def select(self, index) -> "RolloutResult":
        """The members ``index`` (slice, int array or bool mask) as a new result."""
        tr = self.trajectories
        if tr is not None:
            tr = Trajectories(tr.obs[index], tr.actions[index], tr.rewards[index])
        fields = {k: getattr(self, k)[index] for k in _ARRAY_FIELDS}
        return RolloutResult(**fields, trajectories=tr)

    @staticmethod
    def concatenate(parts: list["RolloutResult"]) -> "RolloutResult":
        """Join results member-wise (in order), e.g. from several workers."""
        if not parts:
            raise InvalidInputError("parts: expected at least one RolloutResult, got an empty list")
        fields = {k: np.concatenate([getattr(p, k) for p in parts]) for k in _ARRAY_FIELDS}
        tr = None
        if all(p.trajectories is not None for p in parts):
            tr = Trajectories(
                np.concatenate([p.trajectories.obs for p in parts]),
                np.concatenate([p.trajectories.actions for p in parts]),
                np.concatenate([p.trajectories.rewards for p in parts]),
            )
        return RolloutResult(**fields, trajectories=tr)

    def summary(self) -> dict:
        """Means over the members (JSON-friendly floats)."""
        return {
            "mean_return": float(self.returns.mean()),
            "max_return": float(self.returns.max()),
            "success_rate": float(self.success.mean()),
            "success_depth_rate": float(self.success_depth.mean()),
            "success_distance_rate": float(self.success_distance.mean()),
            "mean_final_distance": float(self.final_distance.mean()),
        }


_ARRAY_FIELDS = (
    "returns", "success", "success_depth", "success_distance", "final_error", "final_distance",
    "min_distance", "max_depth", "final_depth", "clipped_steps", "initial_action",
)


_PROTOCOL = ("dim", "num_params", "population_action", "population_centering")


@dataclass(frozen=True)
class Population:
    """A population checked and centred once (:func:`prepare_population`).

    policy: the architecture template (an ESPolicy, or any object with ``dim``,
    ``num_params``, ``population_action`` and ``population_centering``, e.g. the NF
    baseline). thetas: (P, n) float64 C-contiguous. offsets: (P, dim) potential-minimum
    offsets (zeros for unbiased potentials).
    """

    policy: object
    thetas: np.ndarray
    offsets: np.ndarray

    @property
    def size(self) -> int:
        return int(self.thetas.shape[0])

    def select(self, index) -> "Population":
        """Members ``index`` (slice, int array) as a population (no re-validation)."""
        th = np.ascontiguousarray(self.thetas[index])
        off = np.ascontiguousarray(self.offsets[index])
        return Population(self.policy, th.reshape(-1, self.thetas.shape[1]), off.reshape(-1, self.offsets.shape[1]))

    def repeat(self, k: int) -> "Population":
        """Each member k times in a row (member-major: p0, p0, ..., p1, ...)."""
        return Population(self.policy, np.repeat(self.thetas, k, axis=0), np.repeat(self.offsets, k, axis=0))

    def action(self, x, v) -> np.ndarray:
        """u (P, dim) of member p at x[p], v[p] (N): one compiled call, no re-validation."""
        fast = getattr(self.policy, "population_action_prepared", None)
        if fast is not None:
            return fast(self.thetas, x, v, self.offsets)
        return self.policy.population_action(self.thetas, x, v, None)


def prepare_population(policy, thetas, dim: int, task: str) -> Population:
    """Validate a population for a task of coordinate dimension ``dim`` and centre it
    (one convex solve per member for biased potentials; nothing otherwise)."""
    missing = [name for name in _PROTOCOL if not hasattr(policy, name)]
    if missing:
        raise InvalidInputError(
            f"policy: expected an ESPolicy or a population policy with {', '.join(_PROTOCOL)}; "
            f"{type(policy).__name__} lacks {missing}"
        )
    if policy.dim != dim:
        raise InvalidInputError(f"policy: expected dim {dim} for the {task} task, got dim {policy.dim}")
    try:
        arr = np.asarray(thetas, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"thetas: expected an array (P, {policy.num_params}) of real numbers, got {type(thetas).__name__}") from None
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != policy.num_params or arr.shape[0] < 1:
        raise InvalidInputError(f"thetas: expected shape (P, {policy.num_params}) with P >= 1, got shape {np.shape(thetas)}")
    if not np.isfinite(arr).all():
        raise InvalidInputError("thetas: expected finite parameter values, got NaN or inf")
    arr = np.ascontiguousarray(arr)
    offsets, _ = policy.population_centering(arr)
    return Population(policy, arr, np.ascontiguousarray(offsets, dtype=np.float64))


def check_population(policy, thetas, dim: int, task: str) -> tuple[np.ndarray, np.ndarray]:
    """(thetas (P, n), offsets (P, dim)) of :func:`prepare_population` (older interface)."""
    pop = prepare_population(policy, thetas, dim, task)
    return pop.thetas, pop.offsets


def _check_threads(threads) -> int:
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise InvalidInputError(f"threads: expected an integer >= 1, got {threads!r}")
    return int(threads)


def run_episodes(env, population: Population, starts, *, record: bool = False, threads: int = 1) -> RolloutResult:
    """Episode e of member e of ``population`` from ``starts[e]``, all in lockstep.

    Args:
        env: a :class:`~es_impedance.envs.task.Task` (the hooks above).
        population: :class:`Population` of E members (from :func:`prepare_population`).
        starts: (E, ...) task starts (see the task's ``draw_starts``).
        record: also return the trajectories.
        threads: worker threads (contiguous chunks of episodes; result identical).
    """
    if not isinstance(population, Population):
        raise InvalidInputError(f"population: expected a Population (prepare_population), got {type(population).__name__}")
    threads = _check_threads(threads)
    starts = env.check_starts(starts)
    E = population.size
    if starts.shape[0] != E:
        raise InvalidInputError(f"starts: expected {E} starts (one per episode), got {starts.shape[0]}")
    chunks = [c for c in np.array_split(np.arange(E), min(threads, E)) if c.size]
    if len(chunks) == 1:
        return _run_chunk(env, population, starts, record, 0)
    parts = [(population.select(slice(c[0], c[-1] + 1)), starts[c[0]:c[-1] + 1]) for c in chunks]
    with ThreadPoolExecutor(len(parts)) as pool:
        futures = [pool.submit(_run_chunk, env, pop, st, record, slot) for slot, (pop, st) in enumerate(parts)]
        results = [f.result() for f in futures]
    return RolloutResult.concatenate(results)


def _run_chunk(env, population: Population, starts: np.ndarray, record: bool, slot: int) -> RolloutResult:
    batch = env.episode_batch(starts, slot, record)
    x, v = batch.observe()
    for _ in range(env.horizon):
        batch.step(population.action(x, v))
        x, v = batch.observe()
    return batch.finish(record)


def rollout_starts(env, population: Population, starts, *, record: bool = False, threads: int = 1) -> RolloutResult:
    """Every member on every start of ``starts`` (K, ...): P x K episodes in one batch,
    ordered member-major (episode p K + k = member p, start k). The same K starts for all
    members (common random numbers)."""
    starts = env.check_starts(starts)
    K = starts.shape[0]
    tiled = np.tile(starts, (population.size,) + (1,) * (starts.ndim - 1))
    return run_episodes(env, population.repeat(K), tiled, record=record, threads=threads)


def mean_over_starts(result: RolloutResult, k: int) -> np.ndarray:
    """(P,) mean return over the K starts of each member of a :func:`rollout_starts` result."""
    return result.returns.reshape(-1, k).mean(axis=1)
