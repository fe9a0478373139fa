"""The one result type of every verify check (policy and controller) and the one JSON helper.

A check result says whether a condition held (``passed``), how far from failing the worst
case was (``margin``, >= 0 passes, dimensionless unless ``margin_meaning`` names a unit),
and how that is known (``evidence``):

* ``"proof"``: the condition follows from the object's structure (named in the
  certificate's structural facts); the search still ran as a check of the implementation
  against the structure and found nothing.
* ``"search"``: no counterexample in ``evaluations`` evaluations over the stated domain.

``kind`` is ``"condition"`` (decides pass/fail) or ``"diagnostic"`` (measured and
reported; its ``passed`` records a criterion every correct object meets).

Every report line says one of :data:`STATUSES`: PROVED (passed, from the structure),
PASSED (passed by search or simulation: the line says "searched"), FAILED, ERROR (the
check's code raised) and N/A (the check does not apply to this object:
``details["applicable"]`` is False; it counts as passed, never as proved).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

__all__ = ["CheckResult", "EVIDENCE", "KINDS", "STATUSES", "plain", "finite_float", "exception_cause",
           "raised_result", "report_message"]

EVIDENCE = ("proof", "search")
KINDS = ("condition", "diagnostic")
#: the one vocabulary of every report line and summary (see :attr:`CheckResult.status`)
STATUSES = ("PROVED", "PASSED", "FAILED", "ERROR", "N/A")
_BIG = float(np.finfo(np.float64).max)


def plain(obj: Any) -> Any:
    """numpy -> plain Python; non-finite floats -> the strings 'inf', '-inf', 'nan'
    (strict JSON). Idempotent: plain(plain(x)) == plain(x)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else repr(f)
    return obj


def finite_float(x: Any, default: float = -_BIG) -> float:
    """float(x) clipped to the finite range; NaN or not a number -> ``default``."""
    try:
        f = float(x)
    except (TypeError, ValueError):
        return default
    if math.isnan(f):
        return default
    return float(np.clip(f, -_BIG, _BIG))


@dataclass
class CheckResult:
    """Outcome of one check.

    Attributes:
        name: check name.
        passed: True when the condition held (margin >= 0, no evaluation error, no
            structural fact of this check failed).
        margin: worst normalised margin found (>= 0 passes; never NaN: NaN is -max float).
        tolerance: the main tolerance already folded into ``margin``.
        margin_meaning: what the margin measures (and its unit).
        counterexample: the worst state found (plain JSON types) or None.
        evaluations: number of evaluations (states, samples or simulated runs).
        seconds: wall-clock time of the check (s).
        message: one line; starts with "OK" or "FAILED".
        details: sub-margins and facts (plain JSON types).
        examples: hypothesis examples run (0 for non-hypothesis checks).
        evidence: "proof" or "search" (see the module docstring).
        kind: "condition" or "diagnostic".
    """

    name: str
    passed: bool
    margin: float
    tolerance: float = 0.0
    margin_meaning: str = ""
    counterexample: dict | None = None
    evaluations: int = 0
    seconds: float = 0.0
    message: str = ""
    details: dict = field(default_factory=dict)
    examples: int = 0
    evidence: str = "search"
    kind: str = "condition"

    def __post_init__(self) -> None:
        self.passed = bool(self.passed)
        self.margin = finite_float(self.margin)
        self.tolerance = finite_float(self.tolerance, 0.0)
        self.evaluations = int(self.evaluations)
        self.examples = int(self.examples)
        self.seconds = float(self.seconds)
        self.counterexample = None if self.counterexample is None else plain(self.counterexample)
        self.details = plain(self.details)
        if self.evidence not in EVIDENCE:
            raise ValueError(f"evidence: expected one of {EVIDENCE}, got {self.evidence!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS}, got {self.kind!r}")

    @property
    def proved(self) -> bool:
        return self.passed and self.evidence == "proof"

    @property
    def applicable(self) -> bool:
        """False when the check does not apply to the object (``details["applicable"]`` is
        False, e.g. the moving-goal checks of a controller whose goal jumps): reported N/A."""
        return not (isinstance(self.details, dict) and self.details.get("applicable", True) is False)

    @property
    def status(self) -> str:
        """One of :data:`STATUSES`: ERROR (raised), FAILED, N/A (passed, not applicable),
        PROVED (passed with evidence "proof"), PASSED (passed by search or simulation)."""
        if self.raised:
            return "ERROR"
        if not self.passed:
            return "FAILED"
        if not self.applicable:
            return "N/A"
        return "PROVED" if self.evidence == "proof" and self.kind == "condition" else "PASSED"

    @property
    def raised(self) -> bool:
        """The check's code (or the controller or policy it ran) raised: ``details["error"]``
        holds the one-line cause. A check that raised never passes, whatever its kind."""
        return isinstance(self.details, dict) and bool(self.details.get("error"))

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict) -> "CheckResult":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})

    def fail(self, reason: str) -> None:
        """Mark failed and record ``reason`` (used for structural failures)."""
        self.passed = False
        reasons = list(self.details.get("failure_reasons", []))
        reasons.append(reason)
        self.details["failure_reasons"] = reasons
        self.evidence = "search" if self.evidence == "proof" else self.evidence
        self.message = "FAILED: " + "; ".join(reasons) if self.message.startswith("OK") else self.message + "; " + reason

    def slack_text(self) -> str:
        """The margin as slack beyond the tolerance: how far the worst case is from failing."""
        if self.raised:
            return "raised, no result"
        if not self.applicable and self.passed:
            return "does not apply"
        div = self.details.get("diverged") if isinstance(self.details, dict) else None
        if not self.passed and isinstance(div, dict) and "steps" in div:
            return f"diverged after {div['steps']} steps at {float(div.get('rate', 0.0)):g} Hz"
        if not self.passed:
            return f"violated by {max(-self.margin, 0.0):.2e}"
        if self.margin == 0.0:
            return "holds (no violation)"
        if self.tolerance > 0 and self.margin <= self.tolerance * (1 + 1e-6):
            return f"worst violation {max(self.tolerance - self.margin, 0.0):.1e} of {self.tolerance:.0e} allowed"
        return f"slack {self.margin:.2e}"

    def coverage_statement(self) -> str | None:
        """What the search covered (``details["coverage"]["statement"]``), or None."""
        c = self.details.get("coverage") if isinstance(self.details, dict) else None
        s = c.get("statement") if isinstance(c, dict) else None
        return s if isinstance(s, str) and s else None

    def summary(self) -> str:
        """One line (status of :data:`STATUSES`, name, how it is known, slack, worst
        criterion, evaluations, time) and, for a searched check, a second line "coverage:
        ..." (what the search could miss). How it is known: "structure" (proved),
        "searched" (search or simulation), "diagnostic" (measured, does not decide), "-" (N/A)."""
        if self.kind != "condition":
            how = "diagnostic"
        elif self.status == "N/A":
            how = "-"
        else:
            how = "structure" if self.status == "PROVED" else "searched"
        crit = self.details.get("worst_criterion") if isinstance(self.details, dict) else None
        crit = f" [{crit}]" if crit else ""
        line = (f"{self.status:<6}  {self.name:<26} {how:<10} {self.slack_text()}{crit}, "
                f"{self.evaluations} evals, {self.seconds:.2f} s")
        cover = self.coverage_statement()
        return line if cover is None or self.status == "N/A" else f"{line}\n        coverage: {cover}"

    def report_message(self) -> str:
        """:attr:`message` for a report line: a leading "OK" (the historic prefix of a
        passing check's message, kept in the JSON) reads as this check's :attr:`status`."""
        return report_message(self.message, self.status)


def report_message(message: str, status: str) -> str:
    """``message`` with a leading "OK" replaced by ``status`` ("OK: x" -> "PASSED: x",
    "OK: not applicable (y)" -> "N/A: y")."""
    if status == "N/A" and message.startswith("OK: not applicable"):
        rest = message[len("OK: not applicable"):].strip()
        if rest.startswith("(") and rest.endswith(")"):
            rest = rest[1:-1]
        return f"N/A: {rest}" if rest else "N/A"
    if message.startswith("OK"):
        return status + message[2:]
    return message


def exception_cause(exc: BaseException) -> str:
    """One line: ``Type: message (at file:line in function)``, the innermost frame of the
    traceback (where the exception was raised)."""
    import traceback

    text = " ".join(str(exc).split()) or "(no message)"
    frames = traceback.extract_tb(exc.__traceback__) if exc.__traceback__ is not None else []
    where = f" (at {frames[-1].filename.rsplit('/', 1)[-1]}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    return f"{type(exc).__name__}: {text[:300]}{where}"


def raised_result(name: str, exc: BaseException, seconds: float = 0.0, kind: str = "condition",
                  margin_meaning: str = "") -> CheckResult:
    """The result of a check whose code raised ``exc``: not passed, margin -max float,
    message "ERROR: the check raised <one-line cause>", ``details["error"]`` the cause."""
    cause = exception_cause(exc)
    return CheckResult(name=name, passed=False, margin=-_BIG, margin_meaning=margin_meaning, seconds=seconds,
                       message=f"ERROR: the check raised {cause}", details={"error": cause}, evidence="search",
                       kind=kind)
