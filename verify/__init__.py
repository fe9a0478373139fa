"""verify: check, rather than assume, the properties that the energy-shaping stability
proof rests on.

    import verify
    cert = verify.certify(policy, seed=0)   # any object with dim, potential,
                                            # potential_grad, damping, action
    cert.ok; cert.checks["passivity"].passed; cert.to_json()

Check names: "convexity", "minimum_at_goal", "damping_positive_definite",
"action_structure", "radial_unboundedness", "passivity". Each check is also available on
its own (``verify.check_convexity(policy)`` etc.) and returns a :class:`CheckResult`;
``verify.check_activation(activation)`` checks an Activation's declared facts.
``verify.strategies`` holds the hypothesis strategies (policies, states, inertias,
passive contacts); ``verify.systems`` the random Lagrangian systems.

Command line: ``python -m verify CHECKPOINT [--json OUT]``.
"""

from . import strategies, systems
from .certificate import BUDGETS, Budget, Certificate, certify, structural_facts
from .properties import (
    CHECK_NAMES,
    TOLERANCES,
    CheckResult,
    PolicyEvaluationError,
    check_action_structure,
    check_activation,
    check_convexity,
    check_damping_positive_definite,
    check_minimum_at_goal,
    check_passivity,
    check_radial_unboundedness,
)

__all__ = [
    "BUDGETS",
    "Budget",
    "CHECK_NAMES",
    "Certificate",
    "CheckResult",
    "PolicyEvaluationError",
    "TOLERANCES",
    "certify",
    "check_action_structure",
    "check_activation",
    "check_convexity",
    "check_damping_positive_definite",
    "check_minimum_at_goal",
    "check_passivity",
    "check_radial_unboundedness",
    "strategies",
    "structural_facts",
    "systems",
]
