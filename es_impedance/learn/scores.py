"""A CEM sample's score from its K episodes, one per start of the iteration.

    r_k   = return_k + b * success_k          (b = ``success_bonus`` >= 0, success in {0, 1})
    score = mean_k r_k                         rule "mean" (the default: robust CEM)
    score = min_k r_k                          rule "worst" (the worst start decides)

With rule "mean" and b = 0 the score is the mean return over the starts, the robust CEM of
:mod:`~es_impedance.learn.train` (and with K = 1 the paper's). Rule "worst" with a bonus
larger than the spread of the returns ranks first by whether every start succeeds: a
sample that loses a start that the others keep scores below them all, and among samples
that succeed everywhere but on some starts the least successful start's return decides,
so the search works on the start it misses without trading away the ones it has (the
block's three named starts: experiments/block_geodesic.py).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..envs.rollout import RolloutResult
from ..exceptions import InvalidInputError

__all__ = ["START_SCORE_RULES", "StartScore"]

START_SCORE_RULES = ("mean", "worst")


@dataclass(frozen=True)
class StartScore:
    """How the K episodes of a sample make its score (module docstring).

    Attributes:
        rule: "mean" or "worst" over the K starts.
        success_bonus: b, added to an episode's return when it succeeds (the task's
            default criterion); same units as the return.
    """

    rule: str = "mean"
    success_bonus: float = 0.0

    def __post_init__(self) -> None:
        if self.rule not in START_SCORE_RULES:
            raise InvalidInputError(f"start_score: expected one of {list(START_SCORE_RULES)}, got {self.rule!r}")
        b = self.success_bonus
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b < 0:
            raise InvalidInputError(f"success_bonus: expected a finite number >= 0, got {b!r}")
        object.__setattr__(self, "success_bonus", float(b))

    @property
    def is_mean_return(self) -> bool:
        """True when the score is the plain mean return over the starts."""
        return self.rule == "mean" and self.success_bonus == 0.0

    def __call__(self, result: RolloutResult, k: int) -> np.ndarray:
        """(P,) scores of the P members of a result of P x K episodes (member-major: episode
        p K + j is member p on start j, as :func:`~es_impedance.envs.rollout.rollout_starts`)."""
        returns = result.returns.reshape(-1, k)
        if self.success_bonus:
            returns = returns + self.success_bonus * result.success.reshape(-1, k)
        return returns.mean(axis=1) if self.rule == "mean" else returns.min(axis=1)

    def to_dict(self) -> dict:
        return asdict(self)
