"""One control loop for both interfaces: admittance (EGM: stream a virtual model's joint
references) and torque (a torque interface or the MuJoCo simulation).

    loop = ImpedanceLoop(controller, transport, mode="admittance")   # or mode="torque"
    loop.start(q_expected=robot.q_home)      # raises StartRefused
    result = loop.run(duration=10.0)         # or until Ctrl-C / request_stop()
    loop.log.events                          # every safety event

Each cycle (driven by the robot's feedback):

    receive -> plausibility gate -> watchdog -> checks -> controller -> (admittance:
    integrate the virtual model, limits, tracking clamp, rate limit against the previous
    reference) -> send

Nothing from the wire is trusted before it is checked: feedback passes a
:class:`~es_impedance.egm.plausibility.FeedbackGate` (no more packets than the robot's
EGM rate; joints cannot move faster than the arm can over the real time elapsed since
every accepted packet; a position-controlled arm follows its reference; a force reading
within the sensor's range and rate) and every streamed reference passes a
:class:`~es_impedance.egm.plausibility.ReferenceLimiter` (speed and acceleration limits
against the previously streamed reference, for every reply), so no packet can steer the
arm. An implausible packet holds the loop (resumed after ``resume_packets`` good ones);
``max_implausible`` of them within ``implausible_memory`` s stop it
("implausible_feedback"); two streams on the robot's address stop it
("session_conflict"). The watchdog is fed only by accepted packets that agree with the
reference the controller sent, so feedback that drags away from the reference holds the
loop however plausible its motion.

Both modes evaluate the same :class:`~es_impedance.control.controller.CartesianESController`; the
mode only decides at which state (virtual or measured) and what is sent (references or
torque). A transport is any object with ``receive(timeout) -> Feedback | None``,
``send_reference(q, qd)`` and/or ``send_torque(tau)``, ``close()`` and optionally
``clock()`` (default :func:`time.monotonic`): :class:`~es_impedance.egm.session.EGMSession`,
:class:`~es_impedance.egm.simulated_arm.MuJoCoTorqueTransport`,
:class:`~es_impedance.egm.simulated_arm.MuJoCoEGMTransport`.

Why one module of this length: it is one class, the loop; its methods are the steps of
the cycle above and share the loop's state.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..exceptions import ESImpedanceError, InvalidInputError
from .admittance import StepFlags, VirtualArm, VirtualModelConfig
from .conversions import JointLayout, angles_to_wire, wrench_from_wire
from .errors import StartRefused
from .limit_events import LimitEvents
from .messages import Feedback
from .plausibility import FeedbackGate, ReferenceLimiter
from .safety import SafetyConfig, SafetyLog, Watchdog
from .start_checks import collect_start_samples, start_refusal
from .timing import CycleStats, try_realtime

__all__ = ["ImpedanceLoop", "RunResult", "CycleStats", "try_realtime"]

_SAFETY_STOPS = frozenset({"feedback_lost", "robot_stopped", "feedback_limit", "controller_error",
                           "implausible_feedback", "session_conflict"})


@dataclass
class RunResult:
    """Why and how a run ended. reason: "duration", "cycles", "interrupt", "requested"
    (or the reason given to request_stop) for a clean stop; "feedback_lost",
    "robot_stopped", "feedback_limit", "controller_error", "implausible_feedback"
    (``max_implausible`` implausible packets within ``implausible_memory`` s, or only
    implausible feedback, or feedback that disagrees with the streamed reference, for
    ``stop_after`` s), "session_conflict" (another sender on the robot's address: reused
    sequence numbers, two alternating streams) for a safety stop."""

    reason: str
    cycles: int
    duration: float
    clean: bool  # stopped by request/limit of the run, not by a safety stop
    stats: dict
    events: list


class ImpedanceLoop:
    """The Cartesian ES controller on a robot, in admittance or torque mode.

    Args:
        controller: :class:`~es_impedance.control.controller.CartesianESController`.
        transport: see module docstring.
        mode: "admittance" (references from the virtual model; EGM) or "torque".
        safety: :class:`SafetyConfig` (watchdog, limits, start checks).
        virtual: :class:`VirtualModelConfig` (admittance mode).
        log: a :class:`SafetyLog` to append to (default a new one).
        hold_damping: torque mode's hold: tau = g(q) - hold_damping qd (N m s/rad).
    """

    def __init__(
        self,
        controller,
        transport,
        *,
        mode: str = "admittance",
        safety: SafetyConfig | None = None,
        virtual: VirtualModelConfig | None = None,
        log: SafetyLog | None = None,
        hold_damping: float = 2.0,
    ) -> None:
        if mode not in ("admittance", "torque"):
            raise InvalidInputError(f"mode: expected 'admittance' or 'torque', got {mode!r}")
        self.controller = controller
        self.robot = controller.robot
        self.transport = transport
        self.mode = mode
        self.config = SafetyConfig() if safety is None else safety
        if not isinstance(self.config, SafetyConfig):
            raise InvalidInputError(f"safety: expected a SafetyConfig, got {type(self.config).__name__}")
        self.safety = self.config.resolved(self.robot)
        self.period = self.safety.period
        tol = self.safety.feedback_limit_tolerance
        self._feedback_bounds = (self.safety.hard_lower - tol, self.safety.hard_upper + tol)
        self.log = SafetyLog() if log is None else log
        self.clock = getattr(transport, "clock", None) or time.monotonic
        self.virtual = VirtualArm(controller, self.safety, virtual) if mode == "admittance" else None
        self.hold_damping = float(hold_damping)
        self.watchdog = Watchdog(self.safety.hold_after, self.safety.stop_after)
        # a lock-step simulator transport declares its own feedback period (a 1 kHz torque interface)
        packet_period = getattr(transport, "period", None)
        if not isinstance(packet_period, float) or not 0.0 < packet_period < self.period:
            packet_period = None
        self.gate = FeedbackGate(self.safety, self.robot.velocity_limit, packet_period)
        # the measured wrench reaches the admittance only through the gate's force checks
        self.gate.check_force = self.virtual is not None and self.virtual.config.use_wrench
        self.limiter = ReferenceLimiter(self.safety)
        # a transport that takes a gate (EGMSession) checks each packet before its sequence
        # filter (a rejected forgery cannot advance it); for others the loop checks here
        self._gate_in_transport = hasattr(transport, "gate") and getattr(transport, "gate") is None
        if self._gate_in_transport:
            transport.gate = self.gate
        self.stats = CycleStats()
        self.started = False
        self.cycles = 0
        self.last_feedback: Feedback | None = None
        self.last_command: tuple | None = None  # (q_ref, qd_ref) or (tau,)
        self._limits = LimitEvents()
        self._conflicts0 = 0
        self._gate_conflicts0 = 0
        self._implausible_seen = 0  # gate.implausible at the last cycle (a new one holds the loop)
        self._stop_request: str | None = None
        self._sigint_prev = None
        self._grace = False
        self._rejections: dict[str, int] = {}
        if hasattr(transport, "on_reject") and getattr(transport, "on_reject") is None:
            transport.on_reject = self._on_reject
        self._warm_up()

    def _warm_up(self) -> None:
        """Run every compiled or lazily initialised piece once (the policy kernel loads in
        ~0.3 s on first use), so that the first streamed cycle is not late."""
        q0 = np.array(self.robot.q_home, dtype=np.float64)
        self.controller.torque(q0, np.zeros(self.robot.nq))
        self.limiter.reset(q0)
        self.limiter.limit(q0 + 1e-9)
        scratch = FeedbackGate(self.safety, self.robot.velocity_limit)  # compiles the band kernels
        scratch.check_force, scratch.reference = True, q0.copy()
        scratch.reset(Feedback(q=q0, received=0.0, force=np.zeros(6)))
        scratch.check(Feedback(q=q0 + 1e-9, received=self.period, force=np.zeros(6)))
        if self.virtual is not None:
            self.virtual.reset(q0, np.full(self.robot.nq, 1e-3))
            self.virtual.step(np.zeros(6))
            self.virtual.step(np.full(6, 1e-6))
            self.virtual.brake()
            self.virtual.clamp_to(q0 + 1.0)
            self.virtual.storage()
            self.virtual.reset(q0)
        # the wire conversion with the transport's layout (YuMi's by default; an arm of
        # another size on a torque transport: its own chain order)
        layout = getattr(self.transport, "layout", None)
        if not isinstance(layout, JointLayout) or layout.nq != self.robot.nq:
            layout = JointLayout("chain", tuple(range(self.robot.nq)))
        angles_to_wire(q0, layout)

    # ------------------------------------------------------------------ events
    def _on_reject(self, reason: str, message: str) -> None:
        # every rejection is counted (transport.rejected); the log gets the first 20 of
        # each reason and then every 1000th, so that a flood of bad packets cannot stall the loop
        n = self._rejections.get(reason, 0) + 1
        self._rejections[reason] = n
        if n <= 20 or n % 1000 == 0:
            self.log.record(self.clock(), "packet_rejected", f"feedback packet rejected ({reason}, #{n}): {message}",
                            reason=reason, count=n)

    def request_stop(self, reason: str = "requested") -> None:
        """Ask the loop to stop cleanly at its next cycle (thread-safe); ``reason`` ends
        up in the RunResult and the log."""
        if reason in _SAFETY_STOPS:
            raise InvalidInputError(f"reason: {reason!r} is reserved for safety stops")
        self._stop_request = reason

    # ------------------------------------------------------------------ start
    def _refuse(self, reason: str, message: str, **details) -> None:
        self.log.record(self.clock(), "start_refused", message, reason=reason, **details)
        raise StartRefused(reason, message, details)

    def start(self, q_expected=None) -> Feedback:
        """Check the robot and initialise the virtual model from it.

        Waits for ``start_samples`` consecutive valid feedback packets (at most
        ``start_max_gap`` apart, within ``start_timeout``) and refuses
        (:class:`StartRefused`, logged) when: no or stale feedback; motors off, RAPID
        stopped or EGM not running; joints outside (or within ``joint_margin`` of) a
        limit; the robot moving; or, when ``q_expected`` (rad) is given, the robot
        farther than ``start_tolerance`` from it (wrong arm, layout, calibration or
        start pose). Returns the last feedback."""
        s = self.safety
        if q_expected is not None:
            q_expected = self.robot.check_q(q_expected, "q_expected")
        # A full collection can take hundreds of ms in a large process: do it now, before
        # the feedback checks, never between cycles (run() only freezes what survives).
        gc.collect()
        if hasattr(self.transport, "reset_sequence"):
            self.transport.reset_sequence()
        samples, stale = collect_start_samples(self.transport, s, self.clock)
        refusal = start_refusal(samples, stale, s, self.robot, q_expected)
        if refusal is not None:
            reason, message, details = refusal
            self._refuse(reason, message, **details)
        fb = samples[-1]
        q = fb.q
        if self.virtual is not None:
            self.virtual.reset(q)
        self.limiter.reset(q)
        self.gate.reset(fb)
        self.gate.reference = q.copy() if self.virtual is not None else None
        self._conflicts0 = getattr(self.transport, "conflicts", 0)
        self._gate_conflicts0 = self.gate.conflicts
        self._implausible_seen = self.gate.implausible
        self.watchdog = Watchdog(s.hold_after, s.stop_after)
        self.watchdog.feed(fb.received)
        self.last_feedback = fb
        self.started = True
        self._grace = True
        self.log.record(self.clock(), "started", f"started in {self.mode} mode at q = {np.round(q, 4).tolist()}",
                        q=q, mode=self.mode)
        return fb

    # ------------------------------------------------------------------ one cycle
    def _check_feedback(self, fb: Feedback) -> str | None:
        lo, hi = self._feedback_bounds
        if not ((fb.q >= lo) & (fb.q <= hi)).all():  # also catches NaN
            self.log.record(fb.received, "feedback_limit", "measured joints beyond a hard limit", q=fb.q)
            return "feedback_limit"
        if fb.motors_on is False or fb.rapid_running is False or fb.mci_state in ("stopped", "error"):
            self.log.record(fb.received, "robot_state",
                            f"robot left EGM (motors_on={fb.motors_on}, rapid_running={fb.rapid_running}, "
                            f"mci_state={fb.mci_state})")
            return "robot_stopped"
        return None

    def _wrench(self, fb: Feedback) -> np.ndarray | None:
        cfg = self.virtual.config
        if not cfg.use_wrench or fb.force is None:
            return None
        R = None
        if cfg.wrench_frame == "tool":
            R = fb.pose[1] if fb.pose is not None else self.robot.forward_kinematics(fb.q)[1]
        return self.virtual.filter_wrench(wrench_from_wire(fb.force, cfg.wrench_frame, R))

    def _command(self, fb: Feedback) -> None:
        t = fb.received
        if self.mode == "admittance":
            va = self.virtual
            flags = va.step(self._wrench(fb))
            flags.tracking = va.clamp_to(fb.q)  # fb passed the gate; the limiter bounds what the clamp asks
            self._limits.virtual(self.log, t, flags, va.q, va.v)
            ok = self._send_reference(t)
            lim = self.safety.tracking_limit
            if flags.tracking and lim is not None:
                deficit = np.abs(self.last_command[0] - fb.q) - lim
                if deficit.max() > 1e-9:
                    # the clamp wanted more than the acceleration bound gives: hold (the virtual
                    # model stops pushing; the clamp brings the reference back at the bound)
                    self.watchdog.hold()
                    self.log.record(t, "hold", f"the tracking clamp is {deficit.max():.4f} rad short of the tracking "
                                    "limit within the acceleration bound: holding position until the reference "
                                    "agrees with the arm", reason="tracking_deficit", deficit=float(deficit.max()))
        else:
            if fb.qdot is None:
                raise InvalidInputError("feedback: torque mode needs joint speeds (qdot); EGM reports none")
            tau = self.controller.torque(fb.q, fb.qdot)
            self._torque_checks(t, fb)
            self.last_command = (tau,)
            ok = self.transport.send_torque(tau)
        if not ok:
            self.log.record(t, "send_failed", "command could not be sent")

    def _torque_checks(self, t, fb):
        s = self.safety
        flags = StepFlags(
            speed=bool(np.any(np.abs(fb.qdot) > s.max_speed)),
            joint=bool(np.any(fb.q < s.lower) or np.any(fb.q > s.upper)),
        )
        self._limits.measured(self.log, t, flags, fb.q, fb.qdot)
        if flags.speed or flags.joint:
            self._stop_request = self._stop_request or "feedback_limit"

    def _send_reference(self, t: float) -> bool:
        """Stream the virtual model's state through the rate limiter; where the limiter
        cut a joint, the virtual model takes the streamed value (it never runs ahead of
        what the robot was told)."""
        va = self.virtual
        q_ref, cut = self.limiter.limit(va.q)
        if cut.any():
            va.q = q_ref.copy()
            va.v = np.where(cut, self.limiter.d / self.period, va.v)
        self._limits.rate(self.log, t, cut, q_ref)
        qd_ref = va.v.copy()
        self.last_command = (q_ref, qd_ref)
        self.gate.reference = q_ref
        return self.transport.send_reference(q_ref, qd_ref)

    def _hold_command(self, fb: Feedback | None) -> None:
        if self.mode == "admittance":
            self.virtual.brake()
            measured = fb or self.last_feedback
            if measured is not None:
                self.virtual.clamp_to(measured.q)
            self._send_reference(self.clock())
        else:
            fb = fb or self.last_feedback
            qd = np.zeros(self.robot.nq) if fb.qdot is None else fb.qdot
            tau = self.robot.gravity(fb.q) - self.hold_damping * qd
            self.last_command = (tau,)
            self.transport.send_torque(tau)

    def _resume_ok(self, fb: Feedback) -> bool:
        if not self.safety.resume_after_hold:
            return False
        if self.mode == "admittance" and self.safety.tracking_limit is not None:
            return bool(np.all(np.abs(self.virtual.q - fb.q) <= self.safety.tracking_limit))
        return True

    def _conflicts(self) -> int:
        """Conflicts since start(): sequence numbers reused with other joints (transport)
        and alternations of two streams (gate)."""
        return (getattr(self.transport, "conflicts", 0) - self._conflicts0) + (self.gate.conflicts -
                                                                               self._gate_conflicts0)

    def _stop_implausible(self, now: float, why: str) -> str:
        self.log.record(now, "stop", f"{why}: stop streaming", rejected=self.gate.since_accept,
                        recent=self.gate.recent(now), implausible=self.gate.implausible,
                        late=self.watchdog.lateness(now))
        return "implausible_feedback"

    def step(self) -> str | None:
        """Run one cycle. Returns None to continue or the reason the loop must stop."""
        if not self.started:
            raise InvalidInputError("step: call start() first (it checks the robot and sets the virtual model)")
        wd = self.watchdog
        s = self.safety
        gate = self.gate
        if self._grace:
            # nothing streamed since start(), so nothing to hold: the watchdog starts now
            wd.feed(self.clock())
            self._grace = False
        timeout = max(0.0, wd.next_deadline() - self.clock())
        if wd.state == "hold":
            timeout = min(timeout, self.period)
        fb = self.transport.receive(timeout=timeout)
        t_received = time.perf_counter()
        now = self.clock()
        conflicts = self._conflicts()
        if conflicts >= s.max_conflicts:
            self.log.record(now, "stop", f"{conflicts} conflicts (packets reusing the robot's sequence numbers with "
                            "other joints, or two alternating streams): a second sender on the robot's address; "
                            "stop streaming", conflicts=conflicts)
            return "session_conflict"
        if fb is not None and not self._gate_in_transport:
            reason = self._check_feedback(fb)  # NaN / beyond a hard limit stops before any other check
            if reason:
                self.last_feedback = fb
                return reason
            why = gate.check(fb)
            if why is not None:
                gate.reject(why[0], fb.received)
                self._on_reject(*why)
                fb = None
            else:
                gate.commit(fb)
        if gate.implausible != self._implausible_seen:  # implausible packets since the last cycle
            self._implausible_seen = gate.implausible
            recent = gate.recent(now)
            if recent >= s.max_implausible:
                return self._stop_implausible(now, f"{recent} implausible feedback packets within "
                                                   f"{s.implausible_memory:g} s")
            if wd.state == "running":
                wd.hold()
                self.log.record(now, "hold", f"implausible feedback ({recent} packets within {s.implausible_memory:g} "
                                f"s): holding position until {s.resume_packets} plausible packets agree with the "
                                "reference", reason="implausible_feedback", recent=recent)
        if fb is None:
            prev = wd.state
            state = wd.check(now)
            if state == "stopped":
                if gate.since_accept:
                    return self._stop_implausible(now, f"only implausible feedback for {1e3 * wd.lateness(now):.0f} "
                                                       f"ms ({gate.since_accept} packets rejected)")
                self.log.record(now, "stop", f"feedback lost for {1e3 * wd.lateness(now):.0f} ms: stop streaming",
                                late=wd.lateness(now))
                return "feedback_lost"
            if state == "hold":
                if prev != "hold":
                    self.log.record(now, "hold", f"feedback {1e3 * wd.lateness(now):.1f} ms late: holding position",
                                    late=wd.lateness(now), reason="feedback_late")
                self._hold_command(None)
            return None
        # only accepted feedback that agrees with the reference sent feeds the watchdog
        agrees = gate.agrees(fb.q)
        if agrees:
            wd.feed(fb.received)
        self.last_feedback = fb
        self.stats.skipped += max(0, getattr(self.transport, "last_drained", 1) - 1)
        reason = self._check_feedback(fb)
        if reason:
            return reason
        if not agrees:
            prev = wd.state
            state = wd.check(now)
            if state == "stopped":
                return self._stop_implausible(now, f"the measured joints disagreed with the streamed reference for "
                                                   f"{1e3 * wd.lateness(now):.0f} ms")
            if state == "hold" and prev != "hold":
                err = float(np.max(np.abs(fb.q - gate.reference))) if gate.reference is not None else 0.0
                self.log.record(now, "hold", f"the measured joints disagree with the streamed reference ({err:.4f} "
                                f"rad) for {1e3 * wd.lateness(now):.1f} ms: holding position",
                                late=wd.lateness(now), reason="feedback_disagrees", error=err)
        if wd.state == "hold":
            if not (agrees and gate.streak >= s.resume_packets and self._resume_ok(fb)):
                self._hold_command(fb)
                return None
            wd.resume(fb.received)
            self.log.record(now, "resume", "feedback back: resuming")
        try:
            self._command(fb)
        except ESImpedanceError as exc:
            self.log.record(now, "controller_error", f"{type(exc).__name__}: {exc}")
            return "controller_error"
        t_ready = getattr(self.transport, "last_ready", 0.0)
        if t_ready:
            self.stats.compute.append(time.perf_counter() - t_ready)
            self.stats.receive.append(t_received - t_ready)
            arrival = getattr(self.transport, "last_arrival", None)
            if arrival is not None:
                self.stats.latency.append(time.time() - arrival)
        self.cycles += 1
        return self._stop_request

    # ------------------------------------------------------------------ run
    def _on_sigint(self, signum, frame) -> None:
        if self._stop_request == "interrupt":  # a second Ctrl-C aborts the clean stop
            raise KeyboardInterrupt
        self._stop_request = "interrupt"

    def _clean_stop(self, reason: str) -> None:
        """Brake to rest at the acceleration limit, hold for stop_hold_time (answering
        feedback, or every period while it is late), then go silent. Bounded in time."""
        if reason == "interrupt":
            self.log.record(self.clock(), "interrupt", "interrupted (SIGINT): stopping cleanly")
        t_end = self.clock() + self.safety.stop_hold_time
        if self.virtual is not None:
            t_end += float(np.max(np.abs(self.virtual.v) / self.safety.max_acceleration))
        while self.clock() < t_end:
            fb = self.transport.receive(timeout=self.period)
            if fb is not None:
                self.watchdog.feed(fb.received)
                self.last_feedback = fb
            elif self.watchdog.lateness(self.clock()) > self.safety.stop_after:
                break
            self._hold_command(fb)

    def run(self, duration: float | None = None, max_cycles: int | None = None, *, handle_sigint: bool = True,
            freeze_gc: bool = True, on_cycle=None) -> RunResult:
        """Run until ``duration`` s, ``max_cycles``, Ctrl-C (SIGINT, when called from the
        main thread and ``handle_sigint``), :meth:`request_stop` or a safety stop.

        A clean stop (duration, cycles, interrupt, request) brakes the reference to rest,
        holds it for ``stop_hold_time`` and then stops streaming; a safety stop
        (feedback lost, robot out of EGM, controller error) stops streaming at once
        (the robot's EGM communication timeout then ends the motion). ``freeze_gc``
        moves existing objects out of the garbage collector's way for the run (fewer
        collection pauses). ``on_cycle(loop)``, when given, is called after every cycle
        (e.g. to move the goal with ``loop.controller.set_goal``); keep it short."""
        if not self.started:
            raise InvalidInputError("run: call start() first")
        installed = False
        if handle_sigint and threading.current_thread() is threading.main_thread():
            self._sigint_prev = signal.signal(signal.SIGINT, self._on_sigint)
            installed = True
        if freeze_gc:
            gc.freeze()  # O(1); the full collection ran in start(), before the checks
        t0 = self.clock()
        n0 = self.cycles
        reason = None
        try:
            while reason is None:
                reason = self.step()
                if on_cycle is not None and reason is None:
                    on_cycle(self)
                if reason is None:
                    if duration is not None and self.clock() - t0 >= duration:
                        reason = "duration"
                    elif max_cycles is not None and self.cycles - n0 >= max_cycles:
                        reason = "cycles"
                    elif self._stop_request:
                        reason = self._stop_request
            clean = reason not in _SAFETY_STOPS
            if clean:
                self._clean_stop(reason)
            self.log.record(self.clock(), "stop", f"stopped: {reason}", reason=reason, cycles=self.cycles - n0)
        finally:
            if freeze_gc:
                gc.unfreeze()
            if installed:
                signal.signal(signal.SIGINT, self._sigint_prev)
            self._stop_request = None
        self.started = False
        return RunResult(reason, self.cycles - n0, self.clock() - t0, clean, self.stats.summary(self.period),
                         self.log.to_list())
