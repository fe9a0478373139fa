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

Controllers: ``verify.certify_controller(policy_or_controller, robot="yumi_right", rate=1000)``
(pointwise passivity on the Pinocchio model, MuJoCo closed-loop energy ledgers with random
passive environments, the sample rate at which the ledger breaks, broken-term detection)
and ``verify.certified_bounds(policy)`` (stiffness, force and damping bounds from the
weights alone). Both load lazily (they import MuJoCo and Pinocchio).

Command line: ``python -m verify CHECKPOINT [--json OUT] [--robot yumi_right [--rate 1000]]``.
"""

from . import strategies, systems
from .budget import BUDGETS, Budget, Domain, arm_reach
from .certificate import Certificate, certify, file_sha256, structural_facts
from .registry import check_names, check_seed, register
from .results import CheckResult
from .properties import (
    CHECK_NAMES,
    TOLERANCES,
    PolicyEvaluationError,
    check_action_structure,
    check_activation,
    check_convexity,
    check_damping_positive_definite,
    check_minimum_at_goal,
    check_passivity,
    check_radial_unboundedness,
)



def __getattr__(name):
    if name in ("certify_controller", "ControllerCertificate", "CONTROLLER_CHECK_NAMES"):
        from . import controller

        return getattr(controller, name)
    if name in ("certified_bounds", "CertifiedBounds"):
        from . import bounds

        return getattr(bounds, name)
    raise AttributeError(f"module 'verify' has no attribute {name!r}")


__all__ = [
    "BUDGETS",
    "Domain",
    "arm_reach",
    "check_names",
    "check_seed",
    "file_sha256",
    "register",
    "CertifiedBounds",
    "ControllerCertificate",
    "certified_bounds",
    "certify_controller",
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
