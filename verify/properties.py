"""Behavioural checks of the properties the energy-shaping stability proof rests on: the
public names of every policy-check family in one place (one module per family:
verify.potential_checks, verify.damping_checks, verify.passivity, verify.activation_check;
the shared probe, search and tolerances in verify.search, where the margins are described).
"""

from .activation_check import check_activation
from .damping_checks import check_action_structure, check_damping_positive_definite
from .passivity import check_passivity
from .potential_checks import check_convexity, check_minimum_at_goal, check_radial_unboundedness
from .results import CheckResult
from .search import TOLERANCES, PolicyEvaluationError

__all__ = [
    "CheckResult",
    "PolicyEvaluationError",
    "TOLERANCES",
    "check_convexity",
    "check_minimum_at_goal",
    "check_damping_positive_definite",
    "check_action_structure",
    "check_radial_unboundedness",
    "check_passivity",
    "check_activation",
]
