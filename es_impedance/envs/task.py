"""The task interface: what the rollout driver, training and evaluation call on a task.

A task is a gymnasium environment (``reset``/``step``) that also runs batches of episodes of
P population policies in lockstep. Subclass :class:`Task` and register a
:class:`~es_impedance.envs.registration.TaskSpec` naming the class (one module, e.g.
``es_impedance/envs/task_block2d.py`` or a plugin); the rest of the library reads nothing
else. What a subclass provides:

* ``dim`` (class attribute): the coordinates of the policy, x and v in R^dim;
  ``horizon``: policy steps per episode; ``config``: the task's config dataclass (its
  ``timestep`` (s) and ``frame_skip`` give the policy period, used for videos);
  ``goal_point``: the world position (m) of the controlled point's goal (x = p - goal_point);
* the start distribution: :meth:`nominal_starts`, :meth:`draw_starts` and
  :meth:`check_starts` (a start is whatever the task resets from: a position, a posture);
* the batched rollout: :meth:`episode_batch` returns an :class:`EpisodeBatch` over E
  episodes (one per start), which :func:`~es_impedance.envs.rollout.run_episodes` advances
  with one population action per policy step; ``rollout_population`` (the backends' entry);
* :meth:`initial_action_within_limits`: the rejection test of training's samples;
* ``step``'s info carries "success", "max_insertion_depth" (m; 0.0 where the task has no
  depth), "distance" (m, to the goal) and "clipped_steps" (evaluation reads them).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import gymnasium as gym
import numpy as np

from ..exceptions import InvalidInputError
from .rollout import Population, RolloutResult, prepare_population

__all__ = ["EpisodeBatch", "Task", "config_with_overrides"]


class EpisodeBatch(Protocol):
    """E episodes of one task in lockstep (:meth:`Task.episode_batch`)."""

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """(x (E, dim), v (E, dim)): the policy's inputs now."""

    def step(self, U: np.ndarray) -> None:
        """One policy step of physics with forces U (E, dim)."""

    def finish(self, record: bool) -> RolloutResult:
        """The episodes' returns and criteria (and trajectories when ``record``)."""


class Task(gym.Env):
    """Base class of the learning tasks (module docstring): the hooks the library calls.

    The hooks raise NotImplementedError here; a subclass implements every one of them.
    """

    dim: int
    horizon: int

    @property
    def goal_point(self) -> np.ndarray:
        """World position (m) of the controlled point's goal."""
        raise NotImplementedError(f"{type(self).__name__}.goal_point")

    def nominal_starts(self) -> np.ndarray:
        """(n, ...) the configured starts without noise."""
        raise NotImplementedError(f"{type(self).__name__}.nominal_starts")

    def draw_starts(self, rng: np.random.Generator, k: int, first: int = 0) -> np.ndarray:
        """(k, ...) starts drawn from the configured distribution with ``rng``; draw i uses
        nominal start (first + i) mod n."""
        raise NotImplementedError(f"{type(self).__name__}.draw_starts")

    def check_starts(self, starts) -> np.ndarray:
        """``starts`` (E, ...) as a C-contiguous float64 array, or InvalidInputError naming
        what is wrong (shape, non-finite values, a start outside the task's ranges)."""
        raise NotImplementedError(f"{type(self).__name__}.check_starts")

    def episode_batch(self, starts: np.ndarray, slot: int = 0, record: bool = False) -> EpisodeBatch:
        """An :class:`EpisodeBatch` of E = len(starts) episodes (checked starts). ``slot``
        names the worker thread: a slot's simulation data is never shared between threads."""
        raise NotImplementedError(f"{type(self).__name__}.episode_batch")

    def initial_action_within_limits(self, policy, thetas=None, offsets=None, starts=None) -> np.ndarray:
        """(P,) bool: member p's action at its initial states is within the actuators'
        limits (``policy`` may be a prepared Population)."""
        raise NotImplementedError(f"{type(self).__name__}.initial_action_within_limits")

    def rollout_population(self, policy, thetas=None, seed=None, *, record: bool = False, member_offset: int = 0,
                           threads: int = 1) -> RolloutResult:
        """Episodes of P population members from the task's starts (member p from its own
        start; ``seed`` and ``member_offset`` fix the draws of a noisy start distribution)."""
        raise NotImplementedError(f"{type(self).__name__}.rollout_population")

    # ------------------------------------------------------------------ helpers for subclasses
    def population(self, policy, thetas, offsets, task: str) -> Population:
        """``policy`` itself when it is a prepared Population; else thetas (P, n) prepared
        for this task (validated and centred), or taken as they are with the given offsets."""
        if isinstance(policy, Population):
            return policy
        if offsets is None:
            return prepare_population(policy, thetas, self.dim, task)
        return Population(policy, np.ascontiguousarray(thetas, dtype=np.float64), offsets)


def config_with_overrides(config, overrides: dict, config_class: type):
    """The task config: ``config_class(**overrides)`` when ``config`` is None, else ``config``
    (a ``config_class``) with ``overrides`` replaced."""
    if config is None:
        return config_class(**overrides)
    if not isinstance(config, config_class):
        raise InvalidInputError(f"config: expected a {config_class.__name__} or None, got {type(config).__name__}")
    return replace(config, **overrides) if overrides else config
