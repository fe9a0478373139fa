"""Exceptions of the EGM layer (all subclasses of es_impedance's ESImpedanceError)."""

from __future__ import annotations

from ..exceptions import ESImpedanceError

__all__ = ["EGMError", "WireError", "StartRefused", "UnsupportedCommand"]


class EGMError(ESImpedanceError):
    """Base class of errors raised by es_impedance.egm."""


class WireError(EGMError, ValueError):
    """A message on the wire is malformed: undecodable bytes, a missing field, a joint
    count that does not match the layout, a non-finite value or an out-of-order
    sequence number. The message names the field, the expected and the received value;
    ``field`` names the message field when it is one a reader treats apart (e.g.
    "measuredForce": a non-finite force reading is an implausible one)."""

    def __init__(self, message: str = "", field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class StartRefused(EGMError, RuntimeError):
    """The controller refused to start streaming (no or stale feedback, the robot far from
    the virtual model, moving, near a joint limit, motors off, ...). ``reason`` is a short
    machine-readable key, ``details`` a dict of the numbers behind it."""

    def __init__(self, reason: str, message: str, details: dict | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.details = dict(details or {})


class UnsupportedCommand(EGMError, TypeError):
    """A transport was asked for a command it cannot carry (EGM takes no torque)."""
