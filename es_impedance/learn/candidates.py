"""An iteration's candidate parameter rows, prepared (validated, centred) once: the
rejection test of training and the rollout share them (looked up by their bytes).

A row of a biased potential whose minimum cannot be located
(:class:`~es_impedance.exceptions.MinimumError`) cannot be centred: :meth:`PreparedRows.centrable`
says which rows could, so that training redraws the others instead of rolling them out.
"""

from __future__ import annotations

import numpy as np

from ..envs.rollout import Population, prepare_population
from ..exceptions import MinimumError

__all__ = ["PreparedRows"]


class PreparedRows:
    """Prepare (validate, centre) candidate rows once per iteration for ``policy`` (the
    architecture) on a task of dimension ``dim`` named ``task`` (module docstring)."""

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
        """The prepared population of ``thetas`` (rows not yet prepared are prepared now)."""
        thetas = np.ascontiguousarray(thetas, dtype=np.float64)
        missing = [i for i, th in enumerate(thetas) if th.tobytes() not in self.offsets]
        if missing:
            self(thetas[missing])
        offsets = np.stack([self.offsets[th.tobytes()] for th in thetas])
        return Population(self.policy, thetas, offsets)
