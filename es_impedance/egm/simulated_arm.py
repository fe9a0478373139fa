"""A simulated YuMi arm in MuJoCo with an ABB-like EGM inner loop, and the torque
interface to it.

Inner loop (one EGM cycle, ``period`` s, per the EGM documentation's joint mode):

    v_cmd = speedRef + k (q_ref - q)                   k = pos_gain (1/s); PosCorrGain 0 -> k = 0
    v_cmd = clip(v_cmd, -v_max, v_max)                 joint speed limits
    |v_cmd - v_cmd_prev| <= max_speed_deviation        per cycle (a MaxSpeedDeviation-like bound)

then a stiff joint servo integrates q_d += v_cmd dt and applies
tau = qfrc_bias + Kp (q_d - q) + Kd (v_cmd - qd), clipped to the actuator limits, at
MuJoCo's 1 ms step; q_d stays within ``servo_max_error`` of q (no wind-up against an
obstacle). This imitates what the real robot does with EGM references; it is not ABB's
controller, whose gains and filters are not public.

The scene can hold obstacles (:class:`Box`, e.g. a table under the tool) and an optional
wrist force/torque sensor, which reports the contact wrench on the gripper (base frame,
acting on the tool, about the tool point), as EGM's measuredForce would.

:class:`MuJoCoTorqueTransport` drives the same simulation by torque (a torque interface,
1 kHz by default) so that the torque variant of the controller runs the same code path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..exceptions import InvalidInputError
from .errors import UnsupportedCommand
from .messages import Feedback

__all__ = ["Box", "table", "SimulatedArm", "MuJoCoTorqueTransport", "MuJoCoEGMTransport"]


@dataclass(frozen=True)
class Box:
    """A static box obstacle: centre ``pos`` (m, base frame), half sizes ``size`` (m).

    stiffness / damping: None for MuJoCo's default (rigid) contact, or a compliant
    surface (a spring): contact stiffness (N/m per unit mass-like impedance, MuJoCo's
    direct solref = (-stiffness, -damping))."""

    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    name: str = "obstacle"
    stiffness: float | None = None
    damping: float | None = None


def table(top: float, center=(0.38, -0.2), half=(0.25, 0.25), thickness=0.02, name="table",
          stiffness: float | None = None, damping: float | None = None) -> Box:
    """A table whose top surface is at height ``top`` (m); rigid by default, a compliant
    (spring-like) surface with ``stiffness`` / ``damping`` (see :class:`Box`)."""
    return Box((float(center[0]), float(center[1]), float(top) - thickness), (half[0], half[1], thickness), name,
               stiffness, damping)


def _build_model(robot, obstacles) -> mujoco.MjModel:
    if not obstacles:
        return robot.mj_model
    spec = robot.mj_spec()
    for k, box in enumerate(obstacles):
        if not isinstance(box, Box):
            raise InvalidInputError(f"obstacles[{k}]: expected a Box, got {type(box).__name__}")
        geom = spec.worldbody.add_geom(
            name=f"{box.name}_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(box.size), pos=list(box.pos),
            contype=1, conaffinity=1, rgba=[0.55, 0.45, 0.35, 1.0],
        )
        if box.stiffness is not None:
            damping = 2.0 * math.sqrt(box.stiffness) if box.damping is None else box.damping
            geom.solref = [-float(box.stiffness), -float(damping)]
            geom.solimp = [0.0, 0.95, 0.01, 0.5, 2.0]
    return spec.compile()


class SimulatedArm:
    """MuJoCo simulation of one arm with an ABB-like inner loop (see module docstring).

    Args:
        robot: RobotModel (``load_robot("yumi_right")``).
        q0: initial joints (rad; default q_home).
        obstacles: Box obstacles in the scene.
        period: EGM cycle (s).
        pos_gain: k of the inner loop (1/s).
        speed_limit: |v_cmd| bound (rad/s; default the robot's joint speed limits).
        max_speed_deviation: largest change of v_cmd per cycle (rad/s).
        servo_hz: joint servo bandwidth (Hz); servo_max_error: q_d - q bound (rad).
        force_sensor: report the contact wrench on the gripper body.
    """

    def __init__(
        self,
        robot,
        *,
        q0=None,
        obstacles=(),
        period: float = 0.004,
        pos_gain: float = 25.0,
        speed_limit=None,
        max_speed_deviation: float = 0.2,
        servo_hz: float = 15.0,
        servo_max_error: float = 0.05,
        force_sensor: bool = False,
    ) -> None:
        self.robot = robot
        self.model = _build_model(robot, tuple(obstacles))
        self.data = mujoco.MjData(self.model)
        dt = float(self.model.opt.timestep)
        self.period = float(period)
        self.substeps = max(1, int(round(self.period / dt)))
        if abs(self.substeps * dt - self.period) > 1e-9:
            raise InvalidInputError(f"period: expected a multiple of the MuJoCo timestep {dt} s, got {period}")
        self.pos_gain = float(pos_gain)
        self.speed_limit = np.asarray(robot.velocity_limit if speed_limit is None else speed_limit, dtype=np.float64)
        self.max_speed_deviation = float(max_speed_deviation)
        self.servo_max_error = float(servo_max_error)
        self.force_sensor = bool(force_sensor)
        M = robot.mass_matrix(robot.q_home)
        w = 2.0 * math.pi * float(servo_hz)
        self.kp = np.diag(M) * w * w
        self.kd = np.diag(M) * 2.0 * w
        self.site = robot.tool_site_id
        self.gripper_body = int(self.model.site_bodyid[self.site])
        self._f6 = np.zeros(6)
        self.reset(q0)

    def reset(self, q0=None) -> None:
        q = self.robot.q_home if q0 is None else self.robot.check_q(q0, "q0")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        mujoco.mj_forward(self.model, self.data)
        self.q_d = np.array(q, dtype=np.float64)
        self.v_cmd = np.zeros(self.robot.nq)
        self.q_ref = np.array(q, dtype=np.float64)
        self.qd_ref = np.zeros(self.robot.nq)
        self.time = 0.0

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qdot(self) -> np.ndarray:
        return self.data.qvel.copy()

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()

    def contact_wrench(self) -> np.ndarray:
        """Wrench [f; m] (N, N m) of all contacts on the gripper body, acting on it, in
        the base frame about the tool point (what a wrist F/T sensor would report)."""
        m, d = self.model, self.data
        ps = d.site_xpos[self.site]
        F = np.zeros(3)
        T = np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if b2 == self.gripper_body:
                sign = 1.0
            elif b1 == self.gripper_body:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            frame = c.frame.reshape(3, 3)
            f = sign * (frame.T @ self._f6[:3])
            F += f
            T += np.cross(c.pos - ps, f) + sign * (frame.T @ self._f6[3:])
        return np.concatenate([F, T])

    def any_contact(self) -> bool:
        return self.data.ncon > 0

    # ------------------------------------------------------------------ EGM inner loop
    def set_reference(self, q_ref, qd_ref=None) -> None:
        self.q_ref = np.array(q_ref, dtype=np.float64)
        self.qd_ref = np.zeros(self.robot.nq) if qd_ref is None else np.array(qd_ref, dtype=np.float64)

    def hold(self) -> None:
        """Reference := the current position, zero speed (what a stopped EGM does)."""
        self.set_reference(self.data.qpos, None)

    def egm_cycle(self) -> None:
        """One EGM period of the inner loop and the servo."""
        m, d = self.model, self.data
        q = d.qpos
        v = self.qd_ref + self.pos_gain * (self.q_ref - q)
        np.clip(v, -self.speed_limit, self.speed_limit, out=v)
        dv = np.clip(v - self.v_cmd, -self.max_speed_deviation, self.max_speed_deviation)
        self.v_cmd = self.v_cmd + dv
        dt = m.opt.timestep
        for _ in range(self.substeps):
            self.q_d = self.q_d + dt * self.v_cmd
            err = np.clip(self.q_d - d.qpos, -self.servo_max_error, self.servo_max_error)
            self.q_d = d.qpos + err
            d.ctrl[:] = d.qfrc_bias + self.kp * err + self.kd * (self.v_cmd - d.qvel)
            mujoco.mj_step(m, d)
        self.time += self.period

    # ------------------------------------------------------------------ torque interface
    def torque_step(self, tau, duration: float | None = None) -> None:
        """Apply joint torque ``tau`` (N m, clipped to the actuator range) for
        ``duration`` s (default one MuJoCo step)."""
        m, d = self.model, self.data
        n = 1 if duration is None else max(1, int(round(duration / m.opt.timestep)))
        d.ctrl[:] = tau
        for _ in range(n):
            mujoco.mj_step(m, d)
        self.time += n * m.opt.timestep


class _LockstepTransport:
    """A transport stepping a :class:`SimulatedArm` in lock step (no network); its clock is
    simulation time."""

    def __init__(self, sim: SimulatedArm, period: float) -> None:
        self.sim = sim
        self.period = float(period)
        self.seqno = 0
        self.closed = False
        self.last_ready = 0.0
        self.last_drained = 1

    def clock(self) -> float:
        return self.sim.time

    def close(self) -> None:
        self.closed = True

    def _sensed_wrench(self):
        return self.sim.contact_wrench() if self.sim.force_sensor else None

    def _feedback(self, **fields) -> Feedback:
        self.seqno += 1
        return Feedback(q=self.sim.q, seqno=self.seqno, pose=self.sim.tool_pose(), motors_on=True,
                        rapid_running=True, mci_state="running", received=self.sim.time, **fields)


class MuJoCoTorqueTransport(_LockstepTransport):
    """Torque interface to a :class:`SimulatedArm`, in lock step: :meth:`receive`
    returns the simulated state (with joint speeds and the wrist wrench), :meth:`send_torque`
    applies a torque for one period and advances the simulation. Its :meth:`clock` is
    simulation time, so watchdog and timing checks see no lateness."""

    interface = "torque"

    def __init__(self, sim: SimulatedArm, period: float = 0.001) -> None:
        super().__init__(sim, period)

    def receive(self, timeout: float = 0.0) -> Feedback | None:
        if self.closed:
            return None
        return self._feedback(qdot=self.sim.qdot, wrench=self._sensed_wrench())

    def send_torque(self, tau) -> bool:
        self.sim.torque_step(tau, self.period)
        return True

    def send_reference(self, q, qdot) -> bool:
        raise UnsupportedCommand("send_reference: this transport is a torque interface")


class MuJoCoEGMTransport(_LockstepTransport):
    """The EGM inner loop of a :class:`SimulatedArm` in lock step, without a network:
    position/speed references in, joint feedback (no speeds, as on EGM) out. For fast,
    deterministic tests of admittance mode; the loopback robot serves the same simulation
    over UDP."""

    interface = "reference"

    def __init__(self, sim: SimulatedArm) -> None:
        super().__init__(sim, sim.period)

    def receive(self, timeout: float = 0.0) -> Feedback | None:
        if self.closed:
            return None
        return self._feedback(force=self._sensed_wrench())

    def send_reference(self, q, qdot) -> bool:
        self.sim.set_reference(q, qdot)
        self.sim.egm_cycle()
        return True

    def send_torque(self, tau) -> bool:
        raise UnsupportedCommand("send_torque: EGM carries no torque")
