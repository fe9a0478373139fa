"""verify: check, rather than assume, the properties that the energy-shaping stability
proof rests on, and say how each is known.

    import verify
    cert = verify.certify(policy, seed=0)   # any object with dim, potential,
                                            # potential_grad, damping, action, or a path
    cert.ok; cert.proved; cert.checks["passivity"].passed; cert.checks["passivity"].evidence
    cert.to_json(); verify.Certificate.from_dict(cert.to_dict())   # exact round trip
    verify.certify(policy, workspace=1.5, max_speed=1e4)           # the stated domain (m, m/s)

Check names: "convexity", "minimum_at_goal", "damping_positive_definite",
"action_structure", "radial_unboundedness", "passivity", "gradient_continuity". Each
result (:class:`CheckResult`, the one result type) carries ``evidence`` "proof" (follows
from the policy's structure) or "search" (no counterexample in N evaluations over the
domain), and ``kind`` "condition" or "diagnostic". Checks live in a registry
(:func:`register`; a module ``verify/checks_<topic>.py`` is loaded automatically); seeds
derive from the certificate seed and each check's name; :class:`Budget` has named fields.

Controllers: ``verify.certify_controller(policy, spec=es.ControllerSpec(...))`` or
``(policy_or_controller, robot="yumi_right", rate=1000)`` (pointwise passivity on the
Pinocchio model, MuJoCo closed-loop energy ledgers with random passive environments, the
sample rate at which the ledger breaks, broken-term detection; free-motion convergence as
a diagnostic) and ``verify.certified_bounds(policy)``. Both load lazily (MuJoCo, Pinocchio).

Command line: ``python -m verify CHECKPOINT [--json OUT] [--robot ARM [--rate HZ] | --spec
SPEC.json] [--workspace M] [--max-speed M_PER_S] [--require-proof]``.
"""

from . import strategies, systems
from .budget import BUDGETS, Budget, Domain, arm_reach
from .artefact import PolicyArtefact, artefact_of, rebuild
from .certificate import Certificate, certify, file_sha256, structural_facts
from .reader import CertificateError, read_certificate
from .registry import check_names, check_seed, register
from .results import CheckResult
from .properties import (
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
    if name == "CHECK_NAMES":  # derived from the check registry (plugins included)
        return check_names("policy")
    if name in ("certify_controller", "ControllerCertificate", "CONTROLLER_CHECK_NAMES"):
        from . import controller

        return getattr(controller, name)
    if name in ("certified_bounds", "CertifiedBounds"):
        from . import bounds

        return getattr(bounds, name)
    import importlib
    import importlib.util

    if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a submodule: verify.controller, ...
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'verify' has no attribute {name!r}")


__all__ = [
    "BUDGETS",
    "CertificateError",
    "PolicyArtefact",
    "artefact_of",
    "read_certificate",
    "rebuild",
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
