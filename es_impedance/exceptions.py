"""Exceptions raised by es_impedance.

Every error a user can trigger with bad input is a :class:`ValueError` subclass
(:class:`InvalidInputError`), so ``except ValueError`` keeps working for callers that
do not care about the finer types.
"""

from __future__ import annotations

import contextlib
import sys
import warnings


class ESImpedanceError(Exception):
    """Base class of every error raised on purpose by es_impedance."""


class InvalidInputError(ESImpedanceError, ValueError):
    """An argument has the wrong shape, a non-finite value or an invalid setting.

    The message names the argument, what was expected and what was received.
    """


class NotCenteredError(ESImpedanceError, RuntimeError):
    """A policy with a biased (or offset) potential was asked to act before its
    potential minimum was located and moved to the goal."""


class MinimumError(ESImpedanceError, RuntimeError):
    """The convex program that locates the ICNN minimum failed, is unbounded or
    infeasible, or the minimum is not attained inside the search region."""


class NonFiniteOutputError(ESImpedanceError, FloatingPointError):
    """A computation overflowed (for example extreme parameter magnitudes). Raised
    instead of returning a NaN or infinite torque."""


class PolicyFileError(ESImpedanceError, ValueError):
    """A policy file is malformed, truncated, of an unknown version or does not
    match the configuration it declares."""


class RenderError(ESImpedanceError, RuntimeError):
    """A scene cannot be rendered (no OpenGL context for MuJoCo's offscreen renderer);
    the message names the fix (``MUJOCO_GL=egl``)."""


class RobotModelError(ESImpedanceError, ValueError):
    """A robot model file cannot serve as a fixed-base arm (missing tool frame, a joint
    that is not 1-DOF, a floating base, links without inertia, missing limits), or
    Pinocchio and MuJoCo read it differently. The message names the first problem."""


class ConcurrentUseError(ESImpedanceError, RuntimeError):
    """An object that owns one computation workspace (a controller's Pinocchio data) was
    entered by a second thread while a first was inside it. Results would be silently
    wrong, so the second call raises instead; use one object per thread."""


class SimulationUnstableError(ESImpedanceError, RuntimeError):
    """MuJoCo flagged the simulation as unstable (a warning in ``data.warning``, e.g. a
    bad acceleration that triggers its automatic reset): the state it would return is a
    reset, not a consequence of the action, so it is not returned."""


class PendingTargetWarning(UserWarning):
    """``torque`` was asked for while a goal or stiffness target set by ``set_goal`` /
    ``set_stiffness_scale`` is still pending: the controller moves towards targets in
    ``update(q, qdot, dt)`` only (at its rate limits), and ``torque`` holds the current goal."""


class SampledDataWarning(UserWarning):
    """A controller whose gains the explicit discrete-time loop cannot hold at its rate,
    built with ``strict=False``, or a loaded arm with a joint too light for the usual
    damping at 1 kHz (no rotor armature in the file); the message names the joint, its
    inertia and the fix. See :mod:`es_impedance.control.sampled_data`."""


@contextlib.contextmanager
def command_line_warnings(stream=None):
    """The warnings of a command-line run (``es-impedance``, ``python -m verify``, the
    examples): each distinct message once, as one line ``warning: <message>`` on stderr
    (or ``stream``), without the file name and source line that Python's default display
    adds. A message raised again from another place (an arm loaded twice) is not repeated.
    Warnings turned into errors by the caller's filters (``-W error``) stay errors."""
    shown: set = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if (category, text) in shown:
            return
        shown.add((category, text))
        print(f"warning: {text}", file=stream if stream is not None else sys.stderr, flush=True)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield
