"""Safety settings, the feedback watchdog and the safety-event log.

Watchdog (times from the last accepted feedback that agrees with the streamed reference,
s; the loop also holds at once on implausible feedback, see
:mod:`es_impedance.egm.plausibility`):

    RUNNING --(late > hold_after)--> HOLD --(late > stop_after)--> STOPPED
       ^                               |
       +------(feedback again, robot near the held reference)------+

Every safety event is logged twice: to :mod:`logging` (logger ``es_impedance.egm``,
WARNING for interventions, INFO for start/stop) and as a :class:`SafetyEvent` in the
structured :class:`SafetyLog` (JSON-serialisable). Continuous conditions (speed or
acceleration limiting, joint-limit stops, tracking clamps) are logged when they begin and
when they end, with the number of cycles they lasted.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .._validation import integer_at_least, positive_float
from ..exceptions import InvalidInputError

__all__ = ["SafetyConfig", "SafetyEvent", "SafetyLog", "Watchdog", "LOGGER"]

LOGGER = logging.getLogger("es_impedance.egm")


def _pos(value, name: str, allow_none: bool = False):
    if value is None and allow_none:
        return None
    return positive_float(value, name)


def _pos_vec(value, name: str, n: int, allow_none: bool = False):
    if value is None and allow_none:
        return None
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: expected a number > 0 or an array of shape ({n},), got {value!r}") from None
    if not np.isfinite(arr).all() or np.any(arr <= 0):
        raise InvalidInputError(f"{name}: expected finite values > 0, got {arr}")
    return arr


@dataclass(frozen=True)
class SafetyConfig:
    """Safety settings (SI). ``None`` for a per-joint limit means "derive from the robot".

    period: control period (s), EGM's shortest is 0.004.
    hold_after: feedback later than this (s) -> hold (default 2 periods).
    stop_after: feedback later than this (s) -> stop streaming (default 1 s).
    resume_after_hold: resume when feedback returns during a hold (and the robot is
        within ``tracking_limit`` of the held reference); False: stay held until stop.
    max_speed: reference speed limit (rad/s, scalar or per joint; default half of the
        robot's joint speed limits).
    max_acceleration: reference acceleration limit (rad/s^2; default 10).
    joint_margin: the virtual model is stopped this far (rad) inside each joint limit.
    tracking_limit: the reference is kept within this distance (rad, per joint) of the
        measured joints (None: no clamp). Bounds what the robot's position loop can push
        against an unsensed contact.
    start_tolerance: the measured joints must be within this (rad) of the expected start
        configuration, when one is given.
    start_max_speed: the robot must be still at start (rad/s, finite differences).
    start_samples: consecutive valid feedback packets needed to start.
    start_timeout: give up waiting for them after this (s).
    start_max_gap: largest gap between those packets (s) (default: 5 periods); a longer
        gap, or a robot time (header.tm) that does not advance, restarts the count, and
        the start is refused as stale when no run of ``start_samples`` good packets
        arrives within ``start_timeout``.
    feedback_limit_tolerance: measured joints beyond a hard limit by more than this (rad)
        stop the controller.
    stop_hold_time: on a clean stop, stream a braking / holding reference for this long
        (s) before going silent.
    plausibility_margin: feedback is implausible when a joint moved more than the robot's
        joint speed limit x (elapsed time + one period) + this (rad) since the last
        accepted packet, or stayed farther than ``tracking_limit`` + this from the
        streamed reference (see :mod:`es_impedance.egm.plausibility`).
    implausible_window: how long (s) the measured joints may disagree with the streamed
        reference by more than the tracking limit before such feedback is rejected.
    max_conflicts: packets that reuse a sequence number with different joints, or
        alternations of a rejected and an accepted stream (two senders on the robot's
        address: a forger), tolerated before a safety stop ("session_conflict").
    feedback_burst: packets that may arrive at once (the rate budget's depth); more
        packets than the robot's EGM rate are implausible ("implausible_rate").
    feedback_rate_margin: packets per period the rate budget refills (the robot sends 1;
        the margin absorbs a late tick and clock drift), >= 1.
    max_implausible: implausible packets within ``implausible_memory`` s that stop the
        loop ("implausible_feedback"); the first one holds it.
    implausible_memory: the window (s) of ``max_implausible``.
    resume_packets: after an implausible packet the loop resumes only after this many
        consecutive accepted packets that agree with the reference.
    force_range, torque_range: the force/torque sensor's rated range (N per force
        component, N m per moment component): a measuredForce beyond it (or NaN, inf) is
        implausible and never reaches the admittance (defaults 500 N, 50 N m: set them to
        the sensor's datasheet).
    force_rate, torque_rate: the fastest a reading may change (N/s, N m/s) since the last
        accepted one (plus one period); a faster jump is implausible.
    """

    period: float = 0.004
    hold_after: float | None = None
    stop_after: float = 1.0
    resume_after_hold: bool = True
    max_speed: Any = None
    max_acceleration: Any = 10.0
    joint_margin: float = 0.05
    tracking_limit: Any = 0.1
    start_tolerance: float = 0.05
    start_max_speed: float = 0.02
    start_samples: int = 5
    start_timeout: float = 2.0
    start_max_gap: float | None = None
    feedback_limit_tolerance: float = 0.02
    stop_hold_time: float = 0.1
    plausibility_margin: float = 0.01
    implausible_window: float = 0.05
    max_conflicts: int = 3
    feedback_burst: int = 4
    feedback_rate_margin: float = 1.5
    max_implausible: int = 10
    implausible_memory: float = 1.0
    resume_packets: int = 5
    force_range: float = 500.0
    torque_range: float = 50.0
    force_rate: float = 25_000.0
    torque_rate: float = 2_500.0

    def resolved(self, robot) -> "ResolvedSafety":
        """Validated numbers for ``robot`` (per-joint arrays of shape (nq,))."""
        n = robot.nq
        period = _pos(self.period, "period")
        hold = 2.0 * period if self.hold_after is None else _pos(self.hold_after, "hold_after")
        stop = _pos(self.stop_after, "stop_after")
        if stop <= hold:
            raise InvalidInputError(f"stop_after: expected > hold_after ({hold} s), got {stop}")
        vmax = 0.5 * np.asarray(robot.velocity_limit, dtype=np.float64) if self.max_speed is None else self.max_speed
        vmax = _pos_vec(vmax, "max_speed", n)
        if np.any(vmax > robot.velocity_limit):
            raise InvalidInputError(
                f"max_speed: expected at most the robot's joint speed limits {np.asarray(robot.velocity_limit).tolist()}, "
                f"got {vmax.tolist()}"
            )
        amax = _pos_vec(self.max_acceleration, "max_acceleration", n)
        margin = _pos(self.joint_margin, "joint_margin")
        if np.any(2 * margin >= robot.upper - robot.lower):
            raise InvalidInputError(f"joint_margin: {margin} rad is wider than half a joint's range")
        track = _pos_vec(self.tracking_limit, "tracking_limit", n, allow_none=True)
        samples = self.start_samples
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
            raise InvalidInputError(f"start_samples: expected an integer >= 2, got {samples!r}")
        gap = 5.0 * period if self.start_max_gap is None else _pos(self.start_max_gap, "start_max_gap")
        conflicts = integer_at_least(self.max_conflicts, "max_conflicts", 1)
        burst = integer_at_least(self.feedback_burst, "feedback_burst", 1, "packets at once")
        rate_margin = _pos(self.feedback_rate_margin, "feedback_rate_margin")
        if rate_margin < 1.0:
            raise InvalidInputError(f"feedback_rate_margin: expected >= 1 (the robot sends one packet per period), "
                                    f"got {self.feedback_rate_margin!r}")
        return ResolvedSafety(
            period=period,
            hold_after=hold,
            stop_after=stop,
            resume_after_hold=bool(self.resume_after_hold),
            max_speed=vmax,
            max_acceleration=amax,
            joint_margin=margin,
            lower=np.asarray(robot.lower, dtype=np.float64) + margin,
            upper=np.asarray(robot.upper, dtype=np.float64) - margin,
            hard_lower=np.asarray(robot.lower, dtype=np.float64),
            hard_upper=np.asarray(robot.upper, dtype=np.float64),
            tracking_limit=track,
            start_tolerance=_pos(self.start_tolerance, "start_tolerance"),
            start_max_speed=_pos(self.start_max_speed, "start_max_speed"),
            start_samples=int(samples),
            start_timeout=_pos(self.start_timeout, "start_timeout"),
            start_max_gap=gap,
            feedback_limit_tolerance=_pos(self.feedback_limit_tolerance, "feedback_limit_tolerance"),
            stop_hold_time=_pos(self.stop_hold_time, "stop_hold_time"),
            plausibility_margin=_pos(self.plausibility_margin, "plausibility_margin"),
            implausible_window=_pos(self.implausible_window, "implausible_window"),
            max_conflicts=conflicts,
            feedback_burst=burst,
            feedback_rate_margin=rate_margin,
            max_implausible=integer_at_least(self.max_implausible, "max_implausible", 1, "implausible packets"),
            implausible_memory=_pos(self.implausible_memory, "implausible_memory"),
            resume_packets=integer_at_least(self.resume_packets, "resume_packets", 1, "packets"),
            force_range=_pos(self.force_range, "force_range"),
            torque_range=_pos(self.torque_range, "torque_range"),
            force_rate=_pos(self.force_rate, "force_rate"),
            torque_rate=_pos(self.torque_rate, "torque_rate"),
        )


@dataclass(frozen=True)
class ResolvedSafety:
    period: float
    hold_after: float
    stop_after: float
    resume_after_hold: bool
    max_speed: np.ndarray
    max_acceleration: np.ndarray
    joint_margin: float
    lower: np.ndarray  # soft limits (hard limits -/+ margin)
    upper: np.ndarray
    hard_lower: np.ndarray
    hard_upper: np.ndarray
    tracking_limit: np.ndarray | None
    start_tolerance: float
    start_max_speed: float
    start_samples: int
    start_timeout: float
    start_max_gap: float
    feedback_limit_tolerance: float
    stop_hold_time: float
    plausibility_margin: float
    implausible_window: float
    max_conflicts: int
    feedback_burst: int
    feedback_rate_margin: float
    max_implausible: int
    implausible_memory: float
    resume_packets: int
    force_range: float
    torque_range: float
    force_rate: float
    torque_rate: float


@dataclass(frozen=True)
class SafetyEvent:
    """One safety event. t: controller clock (s); kind: a short key (see SafetyLog.KINDS);
    message: human-readable; data: the numbers behind it (JSON-serialisable)."""

    t: float
    kind: str
    message: str
    data: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _plain(value):
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class SafetyLog:
    """Structured list of :class:`SafetyEvent` plus python logging.

    Kinds: started, start_refused, hold, resume, stop, interrupt, packet_rejected,
    speed_limit, acceleration_limit, joint_limit, tracking_limit, feedback_limit,
    robot_state, controller_error, send_failed, limit_cleared, rate_limit (the streamed
    reference was cut to the speed / acceleration limits against its previous value).
    """

    INFO_KINDS = frozenset({"started", "stop", "limit_cleared", "resume"})

    def __init__(self, max_events: int = 100_000, logger: logging.Logger = LOGGER) -> None:
        self.events: list[SafetyEvent] = []
        self.max_events = int(max_events)
        self.dropped = 0
        self.logger = logger

    def record(self, t: float, kind: str, message: str, **data) -> SafetyEvent:
        ev = SafetyEvent(float(t), kind, message, _plain(data))
        if len(self.events) < self.max_events:
            self.events.append(ev)
        else:
            self.dropped += 1
        level = logging.INFO if kind in self.INFO_KINDS else logging.WARNING
        self.logger.log(level, "[%s] %s", kind, message)
        return ev

    def of_kind(self, kind: str) -> list[SafetyEvent]:
        return [e for e in self.events if e.kind == kind]

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]

    def to_list(self) -> list[dict]:
        return [e.to_dict() for e in self.events]

    def __len__(self) -> int:
        return len(self.events)


class Watchdog:
    """Feedback-lateness state machine: "running" -> "hold" -> "stopped"."""

    def __init__(self, hold_after: float, stop_after: float) -> None:
        self.hold_after = hold_after
        self.stop_after = stop_after
        self.state = "running"
        self.last_feedback: float | None = None

    def feed(self, t: float) -> None:
        self.last_feedback = t

    def lateness(self, t: float) -> float:
        return 0.0 if self.last_feedback is None else t - self.last_feedback

    def next_deadline(self) -> float:
        """Clock time of the next state change if no feedback comes."""
        assert self.last_feedback is not None
        if self.state == "running":
            return self.last_feedback + self.hold_after
        return self.last_feedback + self.stop_after

    def resume(self, t: float) -> bool:
        """Leave "hold" for "running" when the last feedback is fresh at time t (not later
        than ``hold_after``); a stopped watchdog stays stopped. Returns whether running."""
        if self.state == "hold" and self.lateness(t) <= self.hold_after:
            self.state = "running"
        return self.state == "running"

    def hold(self) -> None:
        """Go from "running" to "hold" now (implausible feedback); a stop stays a stop."""
        if self.state == "running":
            self.state = "hold"

    def check(self, t: float) -> str:
        """Advance the state for the current time; returns the state."""
        late = self.lateness(t)
        if self.state != "stopped" and late > self.stop_after:
            self.state = "stopped"
        elif self.state == "running" and late > self.hold_after:
            self.state = "hold"
        return self.state
