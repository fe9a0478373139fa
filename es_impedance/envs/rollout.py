"""Results of batched closed-loop rollouts, shared by the insertion tasks.

A task's ``rollout_population(policy, thetas, ...)`` runs P copies of the simulation in
lockstep, one MjData per member, and evaluates the P energy-shaping policies with ONE
``policy.population_action`` call per policy step. Member p of the population is the
episode a single environment runs through ``reset()``/``step()`` with ``policy`` set to
``thetas[p]`` (same physics calls in the same order; tested to 1e-10 relative), and its
numbers do not depend on which other members share the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidInputError
from ..policy import ESPolicy

__all__ = ["RolloutResult", "Trajectories", "check_population"]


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


def check_population(policy, thetas, dim: int, task: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a population for a task of coordinate dimension ``dim``.

    Returns (thetas (P, n) float64 contiguous, offsets (P, dim) of the potential minima)."""
    if not isinstance(policy, ESPolicy):
        raise InvalidInputError(f"policy: expected an ESPolicy (the architecture template), got {type(policy).__name__}")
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
    return arr, np.ascontiguousarray(offsets)
