"""A loopback EGM robot: a simulated YuMi arm that speaks EGM on 127.0.0.1 only.

It plays the robot controller's side of an EGM joint-mode session: every ``period``
(4 ms) it steps a :class:`~es_impedance.egm.simulated_arm.SimulatedArm` (MuJoCo physics with an
ABB-like inner loop) and sends an EgmRobot message to the controller's port, as a real
controller does (header seqno / tm / MSGTYPE_DATA, feedBack joints + externalJoints +
cartesian + time, planned joints, motor / MCI / RAPID state, measuredForce when a force
sensor is simulated). It accepts EgmSensor corrections (MSGTYPE_CORRECTION, planned
joints, speedRef), rejects malformed or out-of-order ones (counted), applies them after a
configurable lag, can drop packets in both directions with a seeded probability, and ends
the EGM motion (MCI_STOPPED, holding position) when corrections stop for
``comm_timeout`` s after the first one.

    with LoopbackRobot(target_port=session.port) as robot:   # thread; or robot.start()
        ...
    python -m es_impedance.egm.loopback --target-port 6512 --seconds 60   # a process

Every loop is bounded (``max_duration``) and stops by itself; only loopback addresses
are accepted.

Why one module of this length: it is one class, the robot controller's side of the
session, plus the entry point (``main``) that :func:`spawn_loopback_process` runs in a
child process.
"""

from __future__ import annotations

import argparse
import collections
import ipaddress
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from ..exceptions import InvalidInputError
from .conversions import YUMI_LAYOUT, JointLayout
from .errors import WireError
from .messages import decode_sensor_message, encode_robot_message
from .sequence import SequenceFilter
from .simulated_arm import SimulatedArm, table

__all__ = ["LoopbackRobot", "spawn_loopback_process", "main"]


def _check_loopback(host: str, name: str) -> str:
    try:
        ok = ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise InvalidInputError(f"{name}: the loopback robot talks to loopback addresses only (127.0.0.0/8, ::1), got {host!r}")
    return host


class LoopbackRobot:
    """Simulated YuMi arm serving EGM over UDP on 127.0.0.1.

    Args:
        target_port: the controller's EGM port (where feedback is sent).
        arm: "right" or "left" (ignored when ``robot`` is given).
        robot: a RobotModel (default ``load_robot("yumi_" + arm)``).
        target_host: controller address (loopback only).
        period: EGM cycle (s).
        lag: delay (s) before a received correction takes effect (real EGM: 10-20 ms).
        feedback_loss, command_loss: probability of dropping each outgoing feedback /
            incoming correction (seeded by ``seed``).
        comm_timeout: corrections absent this long (s) after the first one -> MCI_STOPPED.
        force_sensor: send measuredForce (the gripper's contact wrench, base frame).
        obstacles: Box obstacles in the scene (see :func:`es_impedance.egm.simulated_arm.table`).
        q0: initial joints (rad; default q_home).
        max_duration: the serving loop ends by itself after this (s).
        paused: start with feedback paused (see :meth:`pause_feedback`).
        sim_options: extra keyword arguments of SimulatedArm (pos_gain, ...).
    """

    def __init__(
        self,
        target_port: int,
        *,
        arm: str = "right",
        robot=None,
        target_host: str = "127.0.0.1",
        period: float = 0.004,
        lag: float = 0.0,
        feedback_loss: float = 0.0,
        command_loss: float = 0.0,
        seed: int = 0,
        comm_timeout: float = 1.0,
        force_sensor: bool = False,
        obstacles=(),
        q0=None,
        layout: JointLayout = YUMI_LAYOUT,
        max_duration: float = 600.0,
        paused: bool = False,
        sim_options: dict | None = None,
        history: int = 60_000,
    ) -> None:
        from ..robots import load_robot

        self.target = (_check_loopback(target_host, "target_host"), int(target_port))
        self.robot = load_robot(f"yumi_{arm}") if robot is None else robot
        self.period = float(period)
        self.lag = float(lag)
        for name, p in (("feedback_loss", feedback_loss), ("command_loss", command_loss)):
            if not (0.0 <= float(p) < 1.0):
                raise InvalidInputError(f"{name}: expected a probability in [0, 1), got {p!r}")
        self.feedback_loss = float(feedback_loss)
        self.command_loss = float(command_loss)
        self.rng = np.random.default_rng(seed)
        self.comm_timeout = float(comm_timeout)
        self.layout = layout
        self.max_duration = float(max_duration)
        if not math.isfinite(self.max_duration) or self.max_duration <= 0:
            raise InvalidInputError(f"max_duration: expected a finite time > 0 (s), got {max_duration!r}")
        self.parent_pid: int | None = None  # serve() ends when this process is no longer the parent
        self.sim = SimulatedArm(self.robot, q0=q0, obstacles=obstacles, period=self.period,
                                force_sensor=force_sensor, **(sim_options or {}))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.address = self.sock.getsockname()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._fifo: collections.deque = collections.deque()
        self._seq_in = SequenceFilter()
        self.seqno = 0
        self.mci_state = "running"
        self.motors_on = True
        self.rapid_running = True
        self._paused_until = math.inf if paused else -math.inf
        self._first_command: float | None = None
        self._last_command: float | None = None
        self._t0 = time.perf_counter()
        # statistics (read under the lock)
        self.sent = 0
        self.dropped_feedback = 0
        self.received = 0
        self.accepted = 0
        self.dropped_commands = 0
        self.rejected: collections.Counter = collections.Counter()
        self.overruns = 0
        self.tick_lateness: collections.deque = collections.deque(maxlen=history)  # s, per cycle
        self.cycles = 0
        self.command_seqnos: collections.deque = collections.deque(maxlen=history)
        self.commands: collections.deque = collections.deque(maxlen=history)  # (t, q_ref, qd_ref)
        self.states: collections.deque = collections.deque(maxlen=history)  # (t, q, contact)

    # ------------------------------------------------------------------ control
    def start(self) -> "LoopbackRobot":
        if self._thread is None:
            self._thread = threading.Thread(target=self.serve, name="egm-loopback-robot", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> "LoopbackRobot":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def elapsed(self) -> float:
        return time.perf_counter() - self._t0

    def pause_feedback(self, seconds: float | None = None) -> None:
        """Stop sending feedback for ``seconds`` (None: until resume_feedback); the
        physics keeps running."""
        with self._lock:
            self._paused_until = math.inf if seconds is None else self.elapsed() + float(seconds)

    def resume_feedback(self) -> None:
        with self._lock:
            self._paused_until = -math.inf

    def set_state(self, *, motors_on: bool | None = None, rapid_running: bool | None = None,
                  mci_state: str | None = None) -> None:
        with self._lock:
            if motors_on is not None:
                self.motors_on = bool(motors_on)
            if rapid_running is not None:
                self.rapid_running = bool(rapid_running)
            if mci_state is not None:
                self.mci_state = mci_state

    def move_to(self, q, qd=None) -> None:
        """Scripted motion (as if RAPID moved the arm): set the inner loop's reference to q
        (rad) with speed reference qd (rad/s), ignoring EGM corrections until the next one."""
        q = self.robot.check_q(q, "q")
        with self._lock:
            self.sim.set_reference(q, qd)

    def make_feedback(self, seqno: int | None = None) -> bytes:
        """An EgmRobot message of the current state (``seqno`` default: the next one)."""
        with self._lock:
            return self._feedback(self.seqno + 1 if seqno is None else seqno)

    def inject(self, data: bytes) -> None:
        """Send raw bytes to the controller from the robot's own address (tests)."""
        self.sock.sendto(bytes(data), self.target)

    def snapshot(self) -> dict:
        """Current state and counters (SI)."""
        with self._lock:
            p, R = self.sim.tool_pose()
            return {
                "t": self.elapsed(), "q": self.sim.q, "qdot": self.sim.qdot, "tool_position": p, "tool_rotation": R,
                "q_ref": self.sim.q_ref.copy(), "qd_ref": self.sim.qd_ref.copy(), "mci_state": self.mci_state,
                "sent": self.sent, "received": self.received, "accepted": self.accepted,
                "rejected": dict(self.rejected), "dropped_feedback": self.dropped_feedback,
                "dropped_commands": self.dropped_commands, "overruns": self.overruns, "cycles": self.cycles,
                "contact": self.sim.any_contact(),
                "tick_lateness_p99": float(np.percentile(list(self.tick_lateness), 99)) if self.tick_lateness else None,
            }

    def history(self) -> dict:
        """Recorded commands and states as arrays (times in s since the robot started)."""
        with self._lock:
            cmds = list(self.commands)
            states = list(self.states)
            seqnos = list(self.command_seqnos)
        out = {"command_seqnos": np.array(seqnos, dtype=np.int64)}
        out["command_t"] = np.array([c[0] for c in cmds])
        out["q_ref"] = np.array([c[1] for c in cmds]).reshape(-1, self.robot.nq)
        out["qd_ref"] = np.array([c[2] for c in cmds]).reshape(-1, self.robot.nq)
        out["state_t"] = np.array([s[0] for s in states])
        out["q"] = np.array([s[1] for s in states]).reshape(-1, self.robot.nq)
        out["contact"] = np.array([s[2] for s in states], dtype=bool)
        return out

    # ------------------------------------------------------------------ the robot's cycle
    def _feedback(self, seqno: int) -> bytes:
        sim = self.sim
        force = sim.contact_wrench() if sim.force_sensor else None
        return encode_robot_message(
            seqno=seqno, tm=int(self.elapsed() * 1000.0), q=sim.data.qpos, layout=self.layout,
            pose=sim.tool_pose(), planned_q=sim.q_ref, force=force, motors_on=self.motors_on,
            rapid_running=self.rapid_running, mci_state=self.mci_state,
            convergence_met=bool(np.max(np.abs(sim.q_ref - sim.data.qpos)) < 1e-3), clock=time.time(),
        )

    def _receive_commands(self, now: float) -> None:
        for _ in range(256):
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.0)
            except (OSError, ValueError):
                return
            if not ready:
                return
            try:
                data, addr = self.sock.recvfrom(65536)
            except ConnectionRefusedError:  # ICMP from a closed controller port
                continue
            except OSError:
                return
            self.received += 1
            if addr != self.target:
                self.rejected["foreign_sender"] += 1
                continue
            try:
                cmd = decode_sensor_message(data, self.layout)
            except WireError:
                self.rejected["malformed"] += 1
                continue
            if not self._seq_in.accept(cmd.seqno):
                self.rejected["out_of_order"] += 1
                continue
            self.accepted += 1
            self.command_seqnos.append(cmd.seqno)
            if self._first_command is None:
                self._first_command = now
            self._last_command = now
            if self.command_loss and self.rng.random() < self.command_loss:
                self.dropped_commands += 1
                continue
            qd = np.zeros(self.robot.nq) if cmd.qd_ref is None else cmd.qd_ref
            self._fifo.append((now + self.lag, cmd.q_ref, qd))

    def _cycle(self) -> None:
        now = self.elapsed()
        with self._lock:
            self._receive_commands(now)
            if self.mci_state == "running":
                ref = None
                while self._fifo and self._fifo[0][0] <= now:
                    ref = self._fifo.popleft()
                if ref is not None:
                    self.sim.set_reference(ref[1], ref[2])
                    self.commands.append((now, ref[1], ref[2]))
                if self._last_command is not None and now - self._last_command > self.comm_timeout:
                    self.mci_state = "stopped"
                    self.sim.hold()
                    self._fifo.clear()
            self.sim.egm_cycle()
            self.cycles += 1
            self.states.append((now, self.sim.data.qpos.copy(), self.sim.any_contact()))
            if now < self._paused_until:
                return
            self.seqno += 1
            if self.feedback_loss and self.rng.random() < self.feedback_loss:
                self.dropped_feedback += 1
                return
            msg = self._feedback(self.seqno)
        try:
            self.sock.sendto(msg, self.target)
            self.sent += 1
        except OSError:
            self.dropped_feedback += 1

    def serve(self, duration: float | None = None, spin: float = 0.0) -> None:
        """The robot's loop (runs in the calling thread); ends after ``duration`` (default
        ``max_duration``) or :meth:`stop`.

        ``spin`` (s): sleep only until this long before each tick and poll the clock from
        there, so ticks start on time (a robot controller's clock) rather than whenever
        the sleeping process wakes; costs that share of a core. Leave 0 when the robot
        runs in a thread beside the controller (polling would hold the GIL)."""
        limit = self.max_duration if duration is None else min(float(duration), self.max_duration)
        if not math.isfinite(limit) or limit <= 0:
            raise InvalidInputError(f"duration: expected a finite time > 0 (s), got {limit!r}")
        spin = max(0.0, float(spin))
        parent = self.parent_pid
        checks = 0
        t_start = time.perf_counter()
        next_t = t_start
        while not self._stop.is_set():
            now = time.perf_counter()
            if now - t_start >= limit:
                break
            if now < next_t:
                if next_t - now > spin:
                    time.sleep(next_t - now - spin)
                continue
            self.tick_lateness.append(now - next_t)
            checks += 1
            if parent is not None and checks % 25 == 0 and os.getppid() != parent:
                break  # the controller that started this process is gone: stop, never linger
            self._cycle()
            next_t += self.period
            if time.perf_counter() - next_t > 2 * self.period:
                self.overruns += 1
                next_t = time.perf_counter()


def spawn_loopback_process(target_port: int, seconds: float, **options) -> subprocess.Popen:
    """Start ``python -m es_impedance.egm.loopback`` in its own process (so the robot's
    clock does not share the controller's interpreter). options: arm, lag, feedback_loss,
    command_loss, force_sensor, table_top, table_stiffness, period, seed, spin."""
    seconds = float(seconds)
    if not math.isfinite(seconds) or seconds <= 0:
        raise InvalidInputError(f"seconds: expected a finite time > 0 (s), got {seconds!r}")
    # the child watches this process and ends itself when it disappears (even on SIGKILL)
    cmd = [sys.executable, "-m", "es_impedance.egm.loopback", "--target-port", str(int(target_port)),
           "--seconds", str(seconds), "--parent-pid", str(os.getpid())]
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            if value:
                cmd.append(flag)
        elif value is not None:
            cmd += [flag, str(value)]
    # its own session: a Ctrl-C in the terminal reaches the controller only, which then
    # stops cleanly while the robot keeps answering, and terminates it
    # stderr goes to a temporary file (proc.stderr_file), so a chatty child never blocks on a full pipe
    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True)
    proc.stderr_file = err
    return proc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(allow_abbrev=False, prog="python -m es_impedance.egm.loopback",
                                 description="Simulated YuMi arm speaking EGM on 127.0.0.1")
    ap.add_argument("--target-port", type=int, required=True, help="the controller's EGM port")
    ap.add_argument("--target-host", default="127.0.0.1")
    ap.add_argument("--arm", choices=("right", "left"), default="right")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--period", type=float, default=0.004)
    ap.add_argument("--lag", type=float, default=0.0)
    ap.add_argument("--feedback-loss", type=float, default=0.0)
    ap.add_argument("--command-loss", type=float, default=0.0)
    ap.add_argument("--force-sensor", action="store_true")
    ap.add_argument("--table-top", type=float, default=None, help="add a table with its top at this height (m)")
    ap.add_argument("--table-stiffness", type=float, default=None, help="compliant table (contact stiffness)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--spin", type=float, default=0.0,
                    help="poll the clock for this long (s) before each tick, so ticks start on time")
    ap.add_argument("--parent-pid", type=int, default=None,
                    help="end as soon as this process is no longer the parent (the controller died)")
    args = ap.parse_args(argv)
    if not math.isfinite(args.seconds) or args.seconds <= 0:
        ap.error(f"--seconds: expected a finite time > 0 (s), got {args.seconds!r}")
    obstacles = () if args.table_top is None else (table(args.table_top, stiffness=args.table_stiffness),)
    robot = LoopbackRobot(args.target_port, arm=args.arm, target_host=args.target_host, period=args.period,
                          lag=args.lag, feedback_loss=args.feedback_loss, command_loss=args.command_loss,
                          seed=args.seed, force_sensor=args.force_sensor, obstacles=obstacles,
                          max_duration=args.seconds + 1.0)
    robot.parent_pid = args.parent_pid
    if args.parent_pid is not None and os.getppid() != args.parent_pid:
        return 1  # the parent died before we started
    signal.signal(signal.SIGTERM, lambda *_: robot._stop.set())
    signal.signal(signal.SIGINT, lambda *_: robot._stop.set())
    robot.serve(args.seconds, spin=args.spin)
    snap = robot.snapshot()
    robot.stop()
    print(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in snap.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
