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
  depth), "distance" (m, to the goal) and "clipped_steps" (evaluation reads them); each
  environment's docstring tables all of its keys.

Normalised actions (``normalize_actions=True``, :meth:`Task.set_action_normalization`): the
action space becomes [-1, 1]^n and an action a maps linearly onto the task's action box
[lo, hi]: u = c + h a with c = (hi + lo) / 2, h = (hi - lo) / 2 (so a = +-1 is the limit
itself, bit for bit on a symmetric box). As gymnasium's RescaleAction, the map does not clip:
a normalised action outside [-1, 1] is a force outside the box, which the task handles as any
such force (clipped to the box and reported by ``info["action_clipped"]``; the reward's effort
penalty sees the commanded force). A non-finite action is refused (InvalidInputError).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import gymnasium as gym
import numpy as np

from .._validation import finite_vector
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
    normalize_actions: bool = False  # set_action_normalization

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
    def set_action_normalization(self, normalize_actions: bool) -> None:
        """Call at the end of ``__init__``, once ``action_space`` is the task's box [lo, hi]
        (physical units): keeps it as ``physical_action_space`` and, when
        ``normalize_actions``, makes ``action_space`` [-1, 1]^n (module docstring). A box
        with an infinite bound cannot be normalised (InvalidInputError)."""
        if not isinstance(normalize_actions, (bool, np.bool_)):
            raise InvalidInputError(f"normalize_actions: expected True or False, got {normalize_actions!r}")
        box = self.action_space
        self.physical_action_space = box
        self.normalize_actions = bool(normalize_actions)
        if not self.normalize_actions:
            return
        if not (np.isfinite(box.low).all() and np.isfinite(box.high).all()):
            raise InvalidInputError(
                f"normalize_actions: expected a bounded action space to map [-1, 1] onto, got the box "
                f"[{box.low.tolist()}, {box.high.tolist()}]; bound it first{self._bound_hint()}")
        self._action_centre = 0.5 * (box.high.astype(np.float64) + box.low)
        self._action_half_range = 0.5 * (box.high.astype(np.float64) - box.low)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=box.shape, dtype=box.dtype)

    def _bound_hint(self) -> str:
        from .registration import task_spec_for

        try:
            option = task_spec_for(self).action_bound_option
        except InvalidInputError:
            return ""
        return "" if option is None else f" (the option {option}=b gives the box [-b, b])"

    def physical_action(self, action) -> np.ndarray:
        """The task's action (physical units, float64 (n,)) of an action of ``action_space``:
        ``action`` itself (checked finite, shape (n,)), or c + h a when normalised."""
        n = getattr(self, "physical_action_space", self.action_space).shape[0]
        a = finite_vector(action, "action", n)
        if not self.normalize_actions:
            return a
        return self._action_centre + self._action_half_range * a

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
