"""A CEM sample's score from its K episodes, one per start of the iteration.

    r_k   = return_k + b * success_k          (b = ``success_bonus`` >= 0, success in {0, 1})
    score = mean_k r_k                         rule "mean" (the default: robust CEM)
    score = min_k r_k                          rule "worst" (the worst start decides)
    score = b * sum_k success_k + min_k return_k
                                               rule "successes" (the number of successful
                                               starts first, then the worst return)

With rule "mean" and b = 0 the score is the mean return over the starts, the robust CEM of
:mod:`~es_impedance.learn.train` (and with K = 1 the paper's).

Rule "worst" with a bonus larger than the spread of the returns ranks a sample that
succeeds everywhere above all others, and otherwise by the return of its worst start that
fails. A start that a sample loses is not seen while another failed start's return is
lower: the search may trade a start it had for progress on the one it misses.

Rule "successes" with b larger than the spread of the worst returns ranks by how many
starts succeed, then by the worst start's return. A sample that loses a start it had
scores about b below the ones that keep it, whatever its other returns, so the search
works on the start it misses without trading away the ones it has (the block's three
named starts: experiments/block_geodesic.py)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..envs.rollout import RolloutResult
from ..exceptions import InvalidInputError

__all__ = ["START_SCORE_RULES", "StartScore"]

START_SCORE_RULES = ("mean", "worst", "successes")


@dataclass(frozen=True)
class StartScore:
    """How the K episodes of a sample make its score (module docstring).

    Attributes:
        rule: "mean" or "worst" over the K starts of return + bonus, or "successes" (the
            bonus per successful start plus the worst return).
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
        if self.rule == "successes":
            return self.success_bonus * result.success.reshape(-1, k).sum(axis=1) + returns.min(axis=1)
        if self.success_bonus:
            returns = returns + self.success_bonus * result.success.reshape(-1, k)
        return returns.mean(axis=1) if self.rule == "mean" else returns.min(axis=1)

    def to_dict(self) -> dict:
        return asdict(self)
