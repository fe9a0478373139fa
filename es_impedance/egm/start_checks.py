"""The checks before a control loop streams anything.

:meth:`ImpedanceLoop.start <es_impedance.egm.control.ImpedanceLoop.start>` waits for
steady feedback (:func:`collect_start_samples`) and refuses to start
(:class:`~es_impedance.egm.errors.StartRefused`, logged) on the first reason that
:func:`start_refusal` finds: no or stale feedback; an unknown robot state; motors off,
RAPID stopped or EGM not running; joints outside (or within ``joint_margin`` of) a limit;
the robot moving; the robot far from where the virtual model starts.
"""

from __future__ import annotations

import numpy as np

from .messages import Feedback
from .safety import ResolvedSafety

__all__ = ["collect_start_samples", "start_refusal"]


def collect_start_samples(transport, safety: ResolvedSafety, clock) -> tuple[list[Feedback], list[float]]:
    """Receive feedback until ``start_samples`` consecutive packets at most
    ``start_max_gap`` apart with advancing robot time (``tm``) arrived, or until
    ``start_timeout``. Returns (the last run of samples, the gap (s) of every broken run;
    0.0 for a repeated ``tm``)."""
    s = safety
    t0 = clock()
    samples: list[Feedback] = []
    stale = []  # (gap s, tm repeated) of every broken run of samples
    while len(samples) < s.start_samples:
        remaining = s.start_timeout - (clock() - t0)
        if remaining <= 0:
            break
        fb = transport.receive(timeout=min(remaining, s.start_max_gap * 1.5 + 0.05))
        if fb is None:
            if samples and clock() - samples[-1].received > s.start_max_gap:
                stale.append(clock() - samples[-1].received)
                samples = []
            continue
        if samples and fb.received - samples[-1].received > s.start_max_gap:
            stale.append(fb.received - samples[-1].received)
            samples = []
        elif samples and fb.tm is not None and samples[-1].tm is not None and fb.tm == samples[-1].tm:
            stale.append(0.0)
            samples = []
        samples.append(fb)
    return samples, stale


def start_refusal(samples: list[Feedback], stale: list[float], safety: ResolvedSafety, robot,
                  q_expected=None) -> tuple[str, str, dict] | None:
    """The first reason not to start, as (reason, message, details), or None when the
    robot may start from ``samples[-1]`` (see the module docstring). ``q_expected``: the
    virtual model's start (rad, already checked) or None."""
    s = safety
    if len(samples) < s.start_samples:
        if stale:
            return (
                "stale_feedback",
                f"stale feedback: no {s.start_samples} consecutive packets at most "
                f"{1e3 * s.start_max_gap:.1f} ms apart with advancing robot time within {s.start_timeout} s "
                f"(largest gap {1e3 * max(stale):.1f} ms)",
                {"gaps": stale[:20]},
            )
        return (
            "no_feedback",
            f"no feedback: {len(samples)} of {s.start_samples} valid packets within {s.start_timeout} s",
            {"received": len(samples)},
        )
    fb = samples[-1]
    missing = [name for name, value in (("motorState", fb.motors_on), ("rapidExecState", fb.rapid_running),
                                        ("mciState", fb.mci_state)) if value is None]
    if missing:
        return ("robot_state_unknown",
                f"feedback lacks {', '.join(missing)}: cannot tell that the motors are on, RAPID runs "
                f"and EGM is active, so the robot is not treated as running", {})
    if fb.motors_on is False:
        return ("motors_off", "robot motors are off", {})
    if fb.rapid_running is False:
        return ("rapid_stopped", "RAPID execution is stopped", {})
    if fb.mci_state in ("stopped", "error"):
        return ("egm_not_running", f"EGM motion state is {fb.mci_state}", {})
    q = fb.q
    if np.any(q < s.lower) or np.any(q > s.upper):
        i = int(np.argmax(np.maximum(s.lower - q, q - s.upper)))
        return (
            "near_joint_limit",
            f"joint {robot.joint_names[i]} at {q[i]:.4f} rad is within {s.joint_margin} rad of its "
            f"limits [{s.hard_lower[i]:.4f}, {s.hard_upper[i]:.4f}]",
            {"q": q},
        )
    dt = samples[-1].received - samples[0].received
    if fb.qdot is not None:
        speed = float(np.max(np.abs(fb.qdot)))
    else:
        speed = float(np.max(np.abs(samples[-1].q - samples[0].q))) / max(dt, 1e-9)
    if speed > s.start_max_speed:
        return ("robot_moving", f"robot moving at {speed:.4f} rad/s (at most {s.start_max_speed})",
                {"speed": speed})
    if q_expected is not None:
        err = np.abs(q - q_expected)
        if err.max() > s.start_tolerance:
            i = int(np.argmax(err))
            return (
                "far_from_model",
                f"robot far from the virtual model's start: joint {robot.joint_names[i]} differs by "
                f"{err[i]:.4f} rad (at most {s.start_tolerance} rad); max error {np.degrees(err.max()):.2f} deg",
                {"error": err, "q": q, "q_expected": q_expected},
            )
    return None
