"""Two verify checks whose code raises ZeroDivisionError (a policy diagnostic and a
controller diagnostic): the fixture of tests/test_verify_errors.py. A check that raised
must be an ERROR that fails the certificate, never a pass. Load it only in a subprocess
(``VERIFY_PLUGINS=plugins.checks_raising python -m verify ...``): registered, it would join
every certificate of the session."""

from __future__ import annotations

from verify.registry import register
from verify.results import CheckResult


def _ratio(numerator: float, denominator: float) -> float:
    return numerator / denominator


@register("policy", "raising_policy_diagnostic", kind="diagnostic", margin_meaning="none (it raises)", order=300)
def raising_policy_diagnostic(ctx) -> CheckResult:
    return CheckResult("raising_policy_diagnostic", True, _ratio(1.0, 0.0), message="OK")


@register("controller", "raising_controller_diagnostic", kind="diagnostic", margin_meaning="none (it raises)")
def raising_controller_diagnostic(ctx) -> CheckResult:
    return CheckResult("raising_controller_diagnostic", True, _ratio(1.0, 0.0), message="OK")
