"""An EGM session with one arm: receive EgmRobot feedback, send EgmSensor corrections.

Built on ``abb_robot_client.egm.EGM`` (UDP + the bundled compiled protobuf): the library
owns the socket and builds and sends the corrections (header MSGTYPE_CORRECTION,
increasing sequence numbers); the robot's packets are parsed with the library's compiled
``EgmRobot`` message. This wrapper adds what a controller needs around it:

* binding to a chosen interface (the library binds every interface; tests and the
  loopback robot use 127.0.0.1 only) and an ephemeral port with ``port=0``; a
  non-loopback bind needs ``robot_ip`` (the first sender on an open network must not own
  the session), and the session then locks onto the address and port of the first
  accepted packet from that IP;
* the unit and joint-order conversion (:mod:`es_impedance.egm.conversions`, SI inside);
* rejection, without a crash, of undecodable packets, packets missing fields or with the
  wrong joint counts or non-finite values, packets from another sender than the robot it
  locked on, and out-of-order or repeated sequence numbers (each rejection counted and
  reported to ``on_reject``); a jump of the sequence number is accepted only when
  several consecutive packets agree
  (:class:`~es_impedance.egm.sequence.SequenceFilter`), and a packet reusing the sequence
  number of any recent packet (accepted or rejected) with other joints, and every 25th
  out-of-order packet, is counted in :attr:`conflicts` (a second sender on the robot's
  address, seen even when the gate rejects one of the two streams);
* an optional plausibility ``gate`` (the control loop installs its
  :class:`~es_impedance.egm.plausibility.FeedbackGate`) that sees each packet before the
  sequence filter, so an implausible forgery cannot advance the sequence; a non-finite
  measuredForce counts as an implausible reading ("implausible_force");
* arrival times: :attr:`Feedback.received` is the kernel's arrival stamp moved onto the
  session clock where Linux stamps packets, so packets drained at once keep the times
  they arrived at (the gate's rate budget and motion band are judged on them);
* draining: when several packets wait (the controller was late), the newest valid one
  is used and the superseded ones are counted as ``skipped``.

The robot opens the session: it sends feedback to (host, port), and corrections go back
to the address that feedback came from.
"""

from __future__ import annotations

import ipaddress
import select
import socket
import struct
import sys
import time
from collections import Counter
from typing import Callable

import numpy as np

from ..exceptions import InvalidInputError
from .conversions import YUMI_LAYOUT, JointLayout, angles_to_wire
from .errors import UnsupportedCommand, WireError
from .messages import Feedback, decode_robot_message, protobuf_module
from .sequence import SequenceFilter

__all__ = ["EGMSession", "interface_towards"]


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def interface_towards(robot_ip: str, port: int = 6510) -> str:
    """The local address the operating system routes to ``robot_ip`` from (the PC's
    address on the robot network); no packet is sent."""
    try:
        ipaddress.ip_address(robot_ip)
    except ValueError:
        raise InvalidInputError(f"robot_ip: expected an IPv4 address, got {robot_ip!r}") from None
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect((robot_ip, int(port)))  # UDP connect: a route lookup, nothing on the wire
        return probe.getsockname()[0]
    except OSError as exc:
        raise InvalidInputError(f"robot_ip: no route to {robot_ip} ({exc})") from None
    finally:
        probe.close()

# Linux: SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) is 35 on every architecture Python runs on;
# the socket module does not export it
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("@qq")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0


def _enable_kernel_stamps(sock) -> bool:
    """Ask the kernel to stamp arriving packets (Linux); False where unsupported."""
    if not sys.platform.startswith("linux") or not _ANC_SIZE:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def _egm_class():
    from abb_robot_client.egm import EGM

    class _BoundEGM(EGM):
        """abb_robot_client's EGM bound to one interface instead of all of them.

        EGM.__init__ binds ('', port); this sets up the same state (socket,
        send_sequence_number, egm_addr, count: abb-robot-client 0.4) on (host, port)."""

        def __init__(self, host: str, port: int) -> None:  # noqa: D401 - see class doc
            self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self.socket.bind((host, port))
            except OSError:
                self.socket.close()
                raise
            self.send_sequence_number = 0
            self.egm_addr = None
            self.count = 0

    return _BoundEGM


class EGMSession:
    """One EGM connection (one arm).

    Args:
        port: UDP port to receive the robot's feedback on (YuMi: commonly 6511 left, 6512
            right; 0 picks a free ephemeral port, see :attr:`port`).
        host: interface to bind ("127.0.0.1" by default; a real robot needs the PC's
            address on the robot network, see :func:`interface_towards`). Any
            non-loopback bind (including "0.0.0.0") requires ``robot_ip``.
        layout: joint layout on the wire (default YuMi: j7 as externalJoints[0]).
        robot_ip: accept feedback only from this IP (required for a non-loopback bind);
            the session locks onto the address and port of the first accepted packet
            (without it, on loopback: of the first valid sender).
        max_seq_jump, resync_after: sequence-number jump accepted at once, and the
            consecutive agreeing packets needed to resynchronise after a larger one
            (see :class:`~es_impedance.egm.sequence.SequenceFilter`).
        gate: plausibility check with ``check(fb)``, ``commit(fb)`` and ``reject()``
            (see :class:`~es_impedance.egm.plausibility.FeedbackGate`), or None.
        on_reject: called as on_reject(reason, message) for each rejected packet.
        decode_planned: also convert the robot's planned joints (Feedback.planned_q).
        clock: monotonic clock (s) that stamps :attr:`Feedback.received`.
        busy_wait: poll the socket in a tight loop instead of sleeping in select(): the
            process keeps its core (and caches) hot, which removes the wake-up cost from
            each cycle (measured here: median cycle about 0.35 -> 0.15 ms) at the price
            of one core at 100 %. Meant for a dedicated control PC. (Sleeping until
            shortly before the packet is due and polling from there was tried: on this
            VM it measured like select(); the cost is the sleep, not the wake-up time.)

    Arrival times: on Linux the socket asks the kernel to stamp each packet
    (SO_TIMESTAMPNS); :attr:`last_arrival` is that stamp (``time.time()`` clock, s) for
    the last accepted packet, so a loop can measure arrival -> answer latency including
    the time its process took to wake up (None where the platform has no stamps).
    """

    def __init__(
        self,
        port: int = 6512,
        *,
        host: str = "127.0.0.1",
        layout: JointLayout = YUMI_LAYOUT,
        robot_ip: str | None = None,
        on_reject: Callable[[str, str], None] | None = None,
        decode_planned: bool = False,
        clock: Callable[[], float] = time.monotonic,
        busy_wait: bool = False,
        max_seq_jump: int | None = 25,
        resync_after: int = 3,
        gate=None,
    ) -> None:
        if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not 0 <= port <= 65535:
            raise InvalidInputError(f"port: expected an integer in 0..65535, got {port!r}")
        if not isinstance(host, str):
            raise InvalidInputError(f"host: expected an interface address (str), got {host!r}")
        if robot_ip is not None:
            try:
                ipaddress.ip_address(robot_ip)
            except ValueError:
                raise InvalidInputError(f"robot_ip: expected an IP address, got {robot_ip!r}") from None
        if not _is_loopback(host) and robot_ip is None:
            raise InvalidInputError(
                f"robot_ip: required when binding {host!r} (not a loopback address): without it the first "
                "sender on the network would own the session; give the robot controller's address"
            )
        if not isinstance(layout, JointLayout):
            raise InvalidInputError(f"layout: expected a JointLayout, got {type(layout).__name__}")
        self.layout = layout
        self.robot_ip = robot_ip
        self.on_reject = on_reject
        self.decode_planned = bool(decode_planned)
        self.clock = clock
        self.busy_wait = bool(busy_wait)
        self._egm = _egm_class()(host, int(port))
        self._sock = self._egm.socket
        self._sock.setblocking(False)  # reads drain until empty; the library only sends on it
        self._message = protobuf_module().EgmRobot()  # reused: ParseFromString clears it first
        self._stamps = _enable_kernel_stamps(self._sock)
        self.last_arrival: float | None = None
        self.host, self.port = self._sock.getsockname()[:2]
        self._robot_addr: tuple | None = None
        self._seq = SequenceFilter(max_seq_jump, resync_after)
        self.gate = gate
        self._recent: dict[int, np.ndarray] = {}  # seqno -> q of the last accepted packets
        self.conflicts = 0
        self.rejected: Counter = Counter()
        self.accepted = 0
        self.skipped = 0
        self.sent = 0
        self.send_failed = 0
        self.last_ready: float = 0.0  # perf_counter when the last accepted packet was readable
        self.last_drained = 0  # valid packets read by the last receive()
        self.closed = False

    # ------------------------------------------------------------------ state
    @property
    def robot_address(self) -> tuple | None:
        """(ip, port) the session is locked onto (None before the first valid packet)."""
        return self._robot_addr

    @property
    def last_sent_seqno(self) -> int | None:
        """Sequence number of the last correction sent (the library numbers 1, 3, 5, ...)."""
        n = self._egm.send_sequence_number
        return None if n == 0 else n - 1

    def reset_sequence(self) -> None:
        """Forget the last feedback sequence number (a new EGM motion may restart it)."""
        self._seq.reset()
        self._recent.clear()

    # ------------------------------------------------------------------ receive
    def _reject(self, reason: str, message: str, t: float | None = None) -> None:
        self.rejected[reason] += 1
        if self.gate is not None and reason.startswith("implausible"):
            self.gate.reject(reason, t)
        if self.on_reject is not None:
            self.on_reject(reason, message)

    def _receive_time(self, arrival: float | None) -> float:
        """The packet's arrival on the session clock: the kernel's stamp (``time.time()``
        clock) moved onto the monotonic clock when both are available (a packet read late,
        or several drained at once, keep their own arrival times), else the clock now."""
        now = self.clock()
        if arrival is not None and self.clock is time.monotonic:
            delay = time.time() - arrival
            if 0.0 <= delay <= 10.0:  # outside: a wall-clock step in between; keep the read time
                return now - delay
        return now

    def _read_one(self) -> tuple[bool, Feedback | None]:
        """Read one packet if any (the socket is non-blocking): (got_packet, valid
        feedback or None). The bytes are parsed with the library's compiled ``EgmRobot``
        (its ``receive_from_robot`` would select again and copy every field to numpy
        arrays we do not use: 17 us against 5 us here)."""
        arrival = None
        try:
            if self._stamps:
                buf, anc, _, addr = self._sock.recvmsg(65536, _ANC_SIZE)
                for level, kind, data in anc:
                    if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
                        sec, nsec = _TIMESPEC.unpack_from(data)
                        arrival = sec + 1e-9 * nsec
            else:
                buf, addr = self._sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return False, None
        except OSError:  # e.g. an ICMP error queued on the UDP socket: nothing to read
            return False, None
        if self._robot_addr is not None and addr != self._robot_addr:
            self._reject("foreign_sender", f"packet from {addr}, locked onto {self._robot_addr}")
            return True, None
        if self._robot_addr is None and self.robot_ip is not None and addr[0] != self.robot_ip:
            self._reject("foreign_sender", f"packet from {addr}, expected robot_ip {self.robot_ip}")
            return True, None
        msg = self._message
        try:
            msg.ParseFromString(buf)
        except Exception as exc:  # google.protobuf.message.DecodeError and upb variants
            self._reject("undecodable", f"packet from {addr} ({len(buf)} B): {type(exc).__name__}: {exc}")
            return True, None
        received = self._receive_time(arrival)
        try:
            fb = decode_robot_message(msg, self.layout, received=received, planned=self.decode_planned)
        except WireError as exc:
            # a non-finite force reading is an implausible one (counted toward hold and stop)
            self._reject("implausible_force" if exc.field == "measuredForce" else "malformed", str(exc), received)
            return True, None
        # every decoded packet's joints are remembered under its sequence number, accepted
        # or not: a second sender reusing the robot's numbers is seen even when the gate
        # rejects one of the two streams
        recent = self._recent
        seen = recent.get(fb.seqno)
        if seen is not None and not np.array_equal(seen, fb.q):
            self.conflicts += 1
            self._reject("sequence_conflict", f"seqno {fb.seqno} arrived again with other joints (max "
                         f"difference {np.abs(seen - fb.q).max():.4g} rad): a second sender on {addr}")
            return True, None
        if seen is None:
            recent[fb.seqno] = fb.q
            if len(recent) > 64:
                del recent[next(iter(recent))]
        gate = self.gate
        if gate is not None:
            why = gate.check(fb)
            if why is not None:
                self._reject(*why, received)
                return True, None
        if not self._seq.accept(fb.seqno):
            self._reject("out_of_order", f"seqno {fb.seqno} not newer than {self._seq.last}")
            # a robot's own packets (almost) never arrive out of order on an EGM network; a
            # steady stream of them means a second sender ahead of it: every 25 count as a conflict
            if self.rejected["out_of_order"] % 25 == 0:
                self.conflicts += 1
            return True, None
        if gate is not None:
            gate.commit(fb)
        if self._robot_addr is None:
            self._robot_addr = addr
            self._egm.egm_addr = addr
        self.last_arrival = arrival
        return True, fb

    def receive(self, timeout: float = 0.0) -> Feedback | None:
        """Wait up to ``timeout`` s for valid feedback; return the newest valid packet
        (older ones waiting with it are counted in :attr:`skipped`), or None."""
        if self.closed:
            return None
        sock = self._sock
        deadline = time.perf_counter() + max(0.0, float(timeout))
        while True:
            if not self.busy_wait:
                ready, _, _ = select.select([sock], [], [], max(0.0, deadline - time.perf_counter()))
                if not ready:
                    return None
            t_ready = time.perf_counter()
            newest, n_valid = None, 0
            for _ in range(1024):  # bounded drain
                got, fb = self._read_one()
                if not got:
                    break
                if fb is not None:
                    newest = fb
                    n_valid += 1
            if newest is not None:
                self.accepted += n_valid
                self.skipped += n_valid - 1
                self.last_drained = n_valid
                self.last_ready = t_ready
                return newest
            if time.perf_counter() >= deadline:
                return None

    # ------------------------------------------------------------------ send
    def send_reference(self, q, qdot) -> bool:
        """Send a joint correction: positions q (rad) and speeds qdot (rad/s), chain order.
        False when no robot address is known yet or the send failed."""
        j, e = angles_to_wire(q, self.layout, "q_ref")
        sj, se = angles_to_wire(qdot, self.layout, "qd_ref")
        if self._robot_addr is None or self.closed:
            self.send_failed += 1
            return False
        self._egm.egm_addr = self._robot_addr
        ok = self._egm.send_to_robot(j, sj, e or None, se or None)
        if ok:
            self.sent += 1
        else:
            self.send_failed += 1
        return bool(ok)

    def send_torque(self, tau) -> bool:
        raise UnsupportedCommand(
            "send_torque: EGM carries joint position and speed references only (no torque); "
            "run the controller in admittance mode"
        )

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._egm.close()

    def __enter__(self) -> "EGMSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"EGMSession({self.host}:{self.port}, layout={self.layout.name!r}, robot={self._robot_addr})"
