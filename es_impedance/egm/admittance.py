"""The virtual arm of admittance mode: the Cartesian ES law acting on a simulated copy of
the arm, whose joint positions and speeds are streamed to a position-controlled robot.

Dynamics of the virtual model (our YuMi model, Pinocchio ABA; same M, C, g as the
controller uses):

    (M(q) + A) qdd + C(q, qd) qd + g(q) = tau_c(q, qd) - D_v qd + J(q)^T w_f

with tau_c the controller torque (:meth:`CartesianESController.torque`, which includes
g(q), so gravity cancels exactly), D_v >= 0 extra viscous joint damping of the virtual
model, and w_f the measured external wrench (base frame, acting on the tool, about the
tool point; low-pass filtered) when a force sensor reports one, and A = diag(a) >= 0
optional added (rotor-like) inertia of the virtual model. Integrated with
semi-implicit Euler (v += h qdd; q += h v), ``substeps`` per control period.

Passivity (what admittance mode guarantees). With the storage of the Cartesian law,
V = V_d(p - p*) + V_rot(R) + 1/2 qd^T (M + A) qd (+ posture / limit potentials),

    dV/dt = -(dissipation of the law) - qd^T D_v qd + qd^T J^T w_f  <=  qd^T J^T w_f,

so the virtual model is passive with respect to the measured (filtered) wrench: the energy
it can give back is bounded by its initial storage plus the work the measured force did
on it. This holds for any added inertia A and damping D_v >= 0: they are the knobs
that make contact with a stiff environment through a delayed position loop calm (more
virtual inertia and damping, slower admittance), which passivity of the virtual model
alone does not ensure. The reference limits keep the inequality: the speed limit scales the whole
velocity vector down (kinetic energy decreases), and the joint-limit stop is an inelastic
impulse in the M metric (v' = v + lambda M^-1 e_i, |v_i'| <= |v_i| same sign, which
lowers 1/2 v^T M v). Two interventions are outside the argument and are logged whenever
active: the acceleration limit (a saturation of the virtual model's acceleration, like
torque saturation) and the tracking clamp (moves the reference back toward the measured
joints, which can add potential energy). Nothing here says anything about forces the
sensor does not see (contacts on the links, a wrench past the sensor's range): against
those the real robot is a position-controlled machine, bounded only by the tracking clamp
and the robot's own supervision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidInputError, NonFiniteOutputError
from .admittance_kernel import ACCELERATION, JOINT, NEED_MINV, SPEED, virtual_integrate
from .safety import ResolvedSafety

__all__ = ["VirtualModelConfig", "VirtualArm", "StepFlags"]


@dataclass(frozen=True)
class VirtualModelConfig:
    """Settings of the virtual model.

    substeps: integration steps per control period (>= 1).
    damping: extra viscous joint damping D_v (N m s/rad, >= 0; default the model's own
        joint damping, the arm's viscous friction).
    added_inertia: A, added to the diagonal of the virtual model's mass matrix (kg m^2,
        >= 0, scalar or per joint): a heavier, calmer virtual arm in contact.
    wrench_frame: frame of the measured wrench on the wire: "base" or "tool".
    wrench_filter_hz: first-order low-pass cutoff of the measured wrench (None: no filter).
    use_wrench: feed the measured wrench to the virtual model when a sensor reports one.
    """

    substeps: int = 2
    damping: object = None
    added_inertia: object = 0.0
    wrench_frame: str = "base"
    wrench_filter_hz: float | None = 30.0
    use_wrench: bool = True


@dataclass
class StepFlags:
    """Which limits acted during one period."""

    speed: bool = False
    acceleration: bool = False
    joint: bool = False
    tracking: bool = False


class VirtualArm:
    """Virtual model driven by ``controller`` (a CartesianESController), one period per
    :meth:`step`. See the module docstring for the dynamics and the guarantee.

    ``compiled`` (default) integrates with the numba kernel
    :func:`es_impedance.egm.admittance_kernel.virtual_integrate` and the controller's compiled torque;
    ``compiled=False`` runs the numpy reference of the same step (the controller's
    :meth:`~es_impedance.control.controller.CartesianESController.torque_reference`), which tests
    compare it against."""

    def __init__(self, controller, safety: ResolvedSafety, config: VirtualModelConfig | None = None, *,
                 compiled: bool = True) -> None:
        config = VirtualModelConfig() if config is None else config
        if not isinstance(config, VirtualModelConfig):
            raise InvalidInputError(f"config: expected a VirtualModelConfig, got {type(config).__name__}")
        self.controller = controller
        self.robot = controller.robot
        self.safety = safety
        self.config = config
        n = self.robot.nq
        self.nq = n
        sub = config.substeps
        if isinstance(sub, bool) or not isinstance(sub, (int, np.integer)) or sub < 1:
            raise InvalidInputError(f"substeps: expected an integer >= 1, got {sub!r}")
        self.substeps = int(sub)
        self.h = safety.period / self.substeps
        damp = self.robot.damping if config.damping is None else config.damping
        try:
            self.damping = np.broadcast_to(np.asarray(damp, dtype=np.float64), (n,)).copy()
        except (TypeError, ValueError):
            raise InvalidInputError(f"damping: expected a scalar or ({n},) array >= 0, got {damp!r}") from None
        if not np.isfinite(self.damping).all() or np.any(self.damping < 0):
            raise InvalidInputError(f"damping: expected finite values >= 0 (N m s/rad), got {self.damping}")
        if config.wrench_frame not in ("base", "tool"):
            raise InvalidInputError(f"wrench_frame: expected 'base' or 'tool', got {config.wrench_frame!r}")
        fc = config.wrench_filter_hz
        if fc is None:
            self._alpha = 1.0
        else:
            fc = float(fc)
            if not math.isfinite(fc) or fc <= 0:
                raise InvalidInputError(f"wrench_filter_hz: expected a number > 0 or None, got {config.wrench_filter_hz!r}")
            self._alpha = 1.0 - math.exp(-2.0 * math.pi * fc * safety.period)
        try:
            added = np.broadcast_to(np.asarray(config.added_inertia, dtype=np.float64), (n,)).copy()
        except (TypeError, ValueError):
            raise InvalidInputError(f"added_inertia: expected a scalar or ({n},) array >= 0, got {config.added_inertia!r}") from None
        if not np.isfinite(added).all() or np.any(added < 0):
            raise InvalidInputError(f"added_inertia: expected finite values >= 0 (kg m^2), got {added}")
        self.added_inertia = added
        # own copy of the model: the added inertia goes on its rotor armature, so ABA and
        # the mass matrix of the virtual model include it and the controller's model is untouched
        self._model = pin.Model(self.robot.pin_model)
        self._model.armature = np.asarray(self.robot.pin_model.armature) + added
        self._data = self._model.createData()
        self._fid = self.robot.tool_frame_id
        self.compiled = bool(compiled)
        self._amax_h = np.ascontiguousarray(safety.max_acceleration * self.h, dtype=np.float64)
        self._no_minv = np.zeros((0, 0))
        self.q = np.array(self.robot.q_home, dtype=np.float64)
        self.v = np.zeros(n)
        self.wrench = np.zeros(6)  # filtered wrench in use (base frame)
        self.energy_in = 0.0  # work done by the wrench on the virtual model (J)
        self.steps = 0

    # ------------------------------------------------------------------ state
    def reset(self, q, v=None) -> None:
        q = self.robot.check_q(q, "q")
        v = np.zeros(self.nq) if v is None else self.robot.check_q(v, "v")
        self.q = q.copy()
        self.v = v.copy()
        self.wrench = np.zeros(6)
        self.energy_in = 0.0
        self.steps = 0

    def mass_matrix(self, q=None) -> np.ndarray:
        """M(q) + A of the virtual model (kg m^2)."""
        q = self.q if q is None else q
        M = pin.crba(self._model, self._data, q)
        M = np.triu(M) + np.triu(M, 1).T
        if not getattr(self.robot, "crba_has_armature", True):
            M[np.diag_indices_from(M)] += self._model.armature
        return M

    def storage(self) -> float:
        """Storage V at the virtual state (J): the controller's potential plus the virtual
        model's kinetic energy 1/2 v^T (M + A) v."""
        return self.controller.potential_energy(self.q) + 0.5 * float(self.v @ self.mass_matrix() @ self.v)

    def filter_wrench(self, wrench) -> np.ndarray:
        """Update the wrench low-pass with a new measurement (base frame) and return it."""
        if wrench is None:
            return self.wrench
        self.wrench = self.wrench + self._alpha * (np.asarray(wrench, dtype=np.float64) - self.wrench)
        return self.wrench

    # ------------------------------------------------------------------ dynamics
    def _minv(self, q) -> np.ndarray:
        Mi = pin.computeMinverse(self._model, self._data, q)
        return np.triu(Mi) + np.triu(Mi, 1).T

    def _joint_stop(self, q, v, h) -> bool:
        """Inelastic M-metric impulses so that q + h v stays inside the soft limits."""
        lo, hi = self.safety.lower, self.safety.upper
        acted = False
        for _ in range(3):
            qn = q + h * v
            bad = np.flatnonzero(((qn < lo) & (v < 0)) | ((qn > hi) & (v > 0)))
            if bad.size == 0:
                break
            Minv = self._minv(q)
            for i in bad:
                bound = lo[i] if v[i] < 0 else hi[i]
                target = (bound - q[i]) / h
                if target * v[i] <= 0:  # already at or past the bound: stop the joint
                    target = 0.0
                target = math.copysign(min(abs(target), abs(v[i])), v[i]) if target else 0.0
                v += ((target - v[i]) / Minv[i, i]) * Minv[:, i]
            acted = True
        return acted

    def _speed_scale(self, v) -> bool:
        r = float(np.max(np.abs(v) / self.safety.max_speed))
        if r > 1.0:
            v /= r
            return True
        return False

    def _integrate_reference(self, q, v, a):
        """numpy substep: (q', v', limit bits) from q, v and the acceleration a."""
        h = self.h
        bits = 0
        dv = h * a
        r = float(np.max(np.abs(dv) / self._amax_h))
        if r > 1.0:
            dv /= r
            bits |= ACCELERATION
        v = v + dv
        if self._joint_stop(q, v, h):
            bits |= JOINT
        if self._speed_scale(v):
            bits |= SPEED
        return q + h * v, v, bits

    def _integrate_compiled(self, q, v, a):
        """The same substep in :func:`es_impedance.egm.admittance_kernel.virtual_integrate` (M^-1 only
        when a joint stop needs it)."""
        s = self.safety
        qn, vn = np.empty(self.nq), np.empty(self.nq)
        args = (self.h, self._amax_h, s.lower, s.upper, s.max_speed, qn, vn)
        bits = virtual_integrate(q, v, a, self._no_minv, *args)
        if bits & NEED_MINV:
            bits = virtual_integrate(q, v, a, self._minv(q), *args)
        return qn, vn, bits

    def step(self, wrench=None) -> StepFlags:
        """Advance one control period. ``wrench``: the already filtered wrench to apply
        (base frame, N / N m) or None. Returns the limits that acted."""
        h = self.h
        m, d, fid = self._model, self._data, self._fid
        q, v = self.q, self.v
        w = None if wrench is None or not np.any(wrench) else np.asarray(wrench, dtype=np.float64)
        if self.compiled:
            torque, integrate, update = self.controller.torque_f64, self._integrate_compiled, self.controller.update_f64
        else:
            torque, integrate, update = self.controller.torque_reference, self._integrate_reference, self.controller.update
        bits = 0
        for k in range(self.substeps):
            # the controller's stateful step once per control period (moves a goal streamed
            # with set_goal through its tank), the pure law at the other substeps
            tau = (update(q, v, h * self.substeps) if k == 0 else torque(q, v)) - self.damping * v
            tau_ext = None
            if w is not None:
                J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
                tau_ext = J.T @ w
                tau += tau_ext
            q, v, code = integrate(q, v, pin.aba(m, d, q, v, tau))
            bits |= code
            if tau_ext is not None:
                self.energy_in += h * float(v @ tau_ext)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise NonFiniteOutputError("virtual model: the state became non-finite; refusing to stream it")
        np.clip(q, self.safety.hard_lower, self.safety.hard_upper, out=q)
        self.q, self.v = q, v
        self.steps += 1
        return StepFlags(speed=bool(bits & SPEED), acceleration=bool(bits & ACCELERATION),
                         joint=bool(bits & JOINT))

    def brake(self) -> StepFlags:
        """One period of braking (hold): the speed falls toward zero at the acceleration
        limit (scaled uniformly, so kinetic energy only falls), positions integrate."""
        flags = StepFlags()
        T = self.safety.period
        v = self.v.copy()
        r = float(np.max(np.abs(v) / (self.safety.max_acceleration * T)))
        v = np.zeros(self.nq) if r <= 1.0 else v * (1.0 - 1.0 / r)
        if self._joint_stop(self.q, v, T):
            flags.joint = True
        self.q = np.clip(self.q + T * v, self.safety.hard_lower, self.safety.hard_upper)
        self.v = v
        return flags

    def clamp_to(self, q_meas) -> bool:
        """Keep the reference within ``tracking_limit`` of the measured joints: clamp q and
        remove (by an M-metric impulse) any speed that drives the error further out."""
        lim = self.safety.tracking_limit
        if lim is None:
            return False
        e = self.q - q_meas
        over = np.flatnonzero(np.abs(e) > lim)
        if over.size == 0:
            return False
        self.q[over] = q_meas[over] + np.sign(e[over]) * lim[over]
        away = [i for i in over if e[i] * self.v[i] > 0]
        if away:
            Minv = self._minv(self.q)
            for i in away:
                self.v += (-self.v[i] / Minv[i, i]) * Minv[:, i]
            self._speed_scale(self.v)
        return True
