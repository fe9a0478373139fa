"""Goals and stiffness that move online, paid from an :class:`~es_impedance.control.tank.EnergyTank`.

:class:`GoalMotion` is the part of :class:`~es_impedance.control.controller.CartesianESController`
that moves the goal towards its target, changes the stiffness scale and runs the velocity
feed-forward, keeping the tank's books (the continuous-time argument, the storage
H = V + T and the power flows P_goal, P_stiff, P_ff it pays: :mod:`es_impedance.control.tank`).

Discrete time (what :meth:`~es_impedance.control.controller.CartesianESController.update`
guarantees at control period dt). At each sample t_k, with the measured state
(q_k, qdot_k) held fixed:

1. Goal step. The goal moves towards the target by at most max_goal_speed dt (m) and
   max_goal_angular_speed dt (rad, along the geodesic). Its EXACT cost at q_k,
   dV = V(q_k; g_{k+1}) - V(q_k; g_k) (compiled potential evaluations, not a
   linearisation), is withdrawn from the tank; a negative dV is returned to it. If the tank
   cannot pay the whole step, the goal moves the fraction s = T / dV of it (V_d is convex
   along the segment, so the translational cost of the fraction is <= s dV; the fraction is
   re-evaluated exactly and dropped if it still costs more than T). Hence
   V(q_k; g_{k+1}) + T_k' = V(q_k; g_k) + T_k exactly (minus what spills at capacity), and
   T never goes below zero (to rounding, clamped at 0 only within 1e-12 J).
2. Stiffness step: the same with dV = (k' - k)(V_d + k_rot V_rot) at q_k (exact: V is
   linear in k); an increase the tank cannot pay is applied as far as it pays.
3. Feed-forward: its sampled injected energy max(P_ff, 0) dt is withdrawn; if the tank
   cannot pay it, the step runs without feed-forward.
4. Refill: the tank receives f min(P_diss(t_{k-1}), P_diss(t_k)) dt_k, i.e. credit only for
   the energy dissipated in the previous, completed period (the smaller of its end-point
   powers).

So goal motion and stiffness changes never raise H at the sampling instants. Between
samples the arm runs the fixed-goal law with the torque held for dt (zero-order hold),
whose energy ledger is the one ``verify.certify_controller`` certifies at its control
rate; the refill (4) and the feed-forward debit (3) are sampled estimates, which is why
f < 1 (default 0.5) keeps a margin. What is NOT guaranteed: without a tank, moving goals
and stiffness changes (``set_goal`` jumps, ``set_stiffness_scale`` applies at once) are
outside the passivity argument; torque saturation, as for the fixed goal; and tracking:
when the tank is empty the goal waits, so a trajectory can lag behind its schedule.

Implementation. For the built-in policy networks, steps 1-4 and the law are ONE compiled
call per update (:func:`es_impedance.control.goal_step_kernel.update_step`; the goal rotation's log/exp
are its own, compared with Pinocchio's in the tests), reading and writing the motion state
(``GoalMotion._ms``) and the tank's state (``EnergyTank._s``) in place; other policies run
the numpy twin ``GoalMotion._update_reference`` (Pinocchio log3/exp3, the policy's own
potential and action, the EnergyTank methods), which is also the reference the compiled
step is tested against, to 1e-12, step by step.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from . import goal_step_kernel as _goal_step
from .exclusive import exclusive
from .goal_step_kernel import (
    M_COST_F,
    M_COST_G,
    M_COST_S,
    M_CREDIT,
    M_DT,
    M_DT_PREV,
    M_FEEDFORWARD,
    M_FF_ON,
    M_FRAC,
    M_KS,
    M_KT,
    M_MOVED,
    M_P_PREV,
    M_ROT_MOVING,
    M_SETTLED,
    M_SIZE,
    M_TANK,
    M_VMAX,
    M_WMAX,
    MIN_FRACTION,
    T_SIZE,
)
from .._validation import positive_float
from ..exceptions import InvalidInputError, NonFiniteOutputError
from ..policy.es_policy import ESPolicy
from .spec import DEFAULTS
from .tank import EnergyTank, UpdateInfo, _Slot

__all__ = ["GoalMotion"]


def _speed(value, name: str, default: float) -> float:
    if value is None:
        return default
    v = positive_float(value, name)
    return v


class GoalMotion:
    """Moving goal, stiffness scale and feed-forward of
    :class:`~es_impedance.control.controller.CartesianESController` (the discrete-time steps of the
    module docstring). The controller provides the law, the kinematics and the potentials;
    this class moves the goal and the scale and keeps the tank's books: for built-in
    policies in ONE compiled call per :meth:`update` (:func:`es_impedance.control.goal_step_kernel.update_step`:
    goal advance, exact payments, law, feed-forward payment, credit), otherwise in its numpy
    twin :meth:`_update_reference` (the reference the tests compare the compiled step with).

    The motion state lives in one float64 array ``_ms`` (slots ``_goal_step.M_*``) that the
    compiled step reads and writes in place; the attributes below are views of its slots.
    """

    stiffness_scale = _Slot("_ms", M_KS, doc="stiffness scale k the law uses now (1: as learned)")
    target_stiffness_scale = _Slot("_ms", M_KT, doc="the scale set_stiffness_scale asked for")
    max_goal_speed = _Slot("_ms", M_VMAX, doc="goal speed limit (m/s)")
    max_goal_angular_speed = _Slot("_ms", M_WMAX, doc="goal angular speed limit (rad/s)")
    feedforward = _Slot("_ms", M_FEEDFORWARD, bool, doc="damping on xdot - xdot*, w - w* (tracking)")
    _goal_settled = _Slot("_ms", M_SETTLED, bool)  # goal == target (no goal step to take)
    _rot_moving = _Slot("_ms", M_ROT_MOVING, bool)  # the goal rotation still moves towards the target's
    _p_prev = _Slot("_ms", M_P_PREV)  # dissipated power at the previous update (W); < 0: none yet
    _dt_prev = _Slot("_ms", M_DT_PREV)

    def _init_motion(self, tank, max_goal_speed, max_goal_angular_speed, feedforward) -> None:
        if isinstance(tank, dict):  # the JSON form (ControllerSpec options): {"capacity", "initial", "fill_fraction"}
            unknown = set(tank) - {"capacity", "initial", "fill_fraction"}
            if unknown or "capacity" not in tank:
                raise InvalidInputError(f"tank: expected a dict with 'capacity' (and optionally 'initial', "
                                        f"'fill_fraction'), got keys {sorted(tank)}")
            tank = EnergyTank(**tank)
        if tank is not None and not isinstance(tank, EnergyTank):
            raise InvalidInputError(f"tank: expected an EnergyTank, its dict or None, got {type(tank).__name__}")
        if not isinstance(feedforward, bool):
            raise InvalidInputError(f"feedforward: expected True or False, got {feedforward!r}")
        self._ms = np.zeros(M_SIZE)
        self._no_tank = np.zeros(T_SIZE)  # what the compiled step gets without a tank (unused)
        self.tank = tank
        self._moves_gradually = tank is not None or max_goal_speed is not None or max_goal_angular_speed is not None
        self.max_goal_speed = _speed(max_goal_speed, "max_goal_speed",
                                     DEFAULTS.tank_goal_speed if tank is not None else math.inf)
        self.max_goal_angular_speed = _speed(max_goal_angular_speed, "max_goal_angular_speed",
                                             DEFAULTS.tank_goal_angular_speed if tank is not None else math.inf)
        self.feedforward = feedforward
        self.stiffness_scale = 1.0
        self.target_stiffness_scale = 1.0
        self._no_ff = np.zeros(6)
        self._v_ref = np.zeros(6)
        self._aux = np.zeros(4)
        self._p_prev = -1.0
        self._dt_prev = 0.0
        self._set_info(1.0, 0.0, 0.0, 0.0, False, 0.0)

    @property
    def tank(self) -> EnergyTank | None:
        """The :class:`EnergyTank` that pays goal motion and stiffness changes (None: none)."""
        return self._tank

    @tank.setter
    def tank(self, tank) -> None:
        if tank is not None and not isinstance(tank, EnergyTank):
            raise InvalidInputError(f"tank: expected an EnergyTank or None, got {type(tank).__name__}")
        self._tank = tank
        self._tk = self._no_tank if tank is None else tank._s
        self._ms[M_TANK] = 0.0 if tank is None else 1.0

    def __copy__(self):
        """Shallow copy (as copy.copy) whose motion state is its own (the tank stays shared)."""
        c = object.__new__(type(self))
        c.__dict__.update(self.__dict__)
        c._ms, c._v_ref, c._aux = self._ms.copy(), self._v_ref.copy(), self._aux.copy()
        return c

    # ------------------------------------------------------------------ targets
    @exclusive
    def set_stiffness_scale(self, k: float) -> None:
        """Scale k > 0 of the shaped potential V_d and the rotational stiffness (1: as
        learned). With a tank the change is applied by :meth:`update` and paid from (an
        increase) or returned to (a decrease) the tank, an increase only as far as the tank
        pays; without a tank it applies at once (not covered by the guarantee)."""
        k = positive_float(k, "k")
        if not math.isfinite(k):
            raise InvalidInputError(f"k: expected a finite stiffness scale > 0, got {k!r}")
        self.target_stiffness_scale = k
        if self.tank is None:
            self.stiffness_scale = k

    def total_energy(self, q, qdot) -> float:
        """H = storage(q, qdot) + tank energy (J): the storage function of the closed loop
        with the tank (without a tank: the storage)."""
        T = 0.0 if self.tank is None else self.tank.energy
        return self.storage(q, qdot) + T

    def _motion_state(self) -> dict:
        """Copy of everything :meth:`update` changes (for reruns from the same start)."""
        tank = self.tank
        return {
            "goal": (self.goal_position.copy(), self.goal_rotation.copy()),
            "target": (self.target_position.copy(), self.target_rotation.copy()),
            "ms": self._ms.copy(), "v_ref": self._v_ref.copy(),
            "tank": None if tank is None else tank._s.copy(),
        }

    def _restore_motion_state(self, state: dict) -> None:
        self.goal_position, self.goal_rotation = (a.copy() for a in state["goal"])
        self.target_position, self.target_rotation = (a.copy() for a in state["target"])
        self._ms[:] = state["ms"]
        self._v_ref[:] = state["v_ref"]
        if self.tank is not None and state["tank"] is not None:
            self.tank._s[:] = state["tank"]

    def _set_info(self, frac, cost_g, cost_s, cost_f, ff, credited) -> None:
        self._ms[[M_FRAC, M_COST_G, M_COST_S, M_COST_F, M_FF_ON, M_CREDIT]] = (frac, cost_g, cost_s, cost_f,
                                                                              float(ff), credited)

    @property
    def last_update(self) -> UpdateInfo:
        """:class:`UpdateInfo` of the latest :meth:`update`."""
        ms = self._ms
        return UpdateInfo(float(ms[M_FRAC]), float(ms[M_COST_G]), float(ms[M_COST_S]), float(ms[M_COST_F]),
                          bool(ms[M_FF_ON]), float(ms[M_CREDIT]), math.nan if self.tank is None else self.tank.energy)

    # ------------------------------------------------------------------ the control step
    @exclusive
    def update(self, q, qdot, dt) -> np.ndarray:
        """The stateful control step: advance the goal, the stiffness scale and the tank by
        dt (s, the control period the torque is held for) and return the joint torque
        (nq,) in N m at joint positions q (rad) and velocities qdot (rad/s).

        With a constant goal and scale (and no feed-forward motion) the torque equals
        :meth:`torque`; the tank is credited with fill_fraction of the dissipated energy."""
        q, qdot = self._check_state(q, qdot)
        return self._step(q, qdot, dt)

    @exclusive
    def _update(self, q, qdot, dt) -> np.ndarray:
        """:meth:`update` for q, qdot already float64 arrays (nq,) (callers that produce the
        state themselves, as ``_torque``); non-finite states still raise (in the kernel)."""
        return self._step(q, qdot, dt)

    def _step(self, q, qdot, dt) -> np.ndarray:
        """update/_update once the lock is held and q, qdot are float64 arrays (nq,)."""
        if not (type(dt) is float and 0.0 < dt < math.inf):
            dt = positive_float(dt, "dt", unit="s")
            if not math.isfinite(dt):
                raise InvalidInputError(f"dt: expected a finite control period > 0 in s, got {dt!r}")
        pol = self.policy
        if not (type(pol) is ESPolicy and pol.uses_kernel):
            return self._update_reference(q, qdot, dt)
        ms = self._ms
        ms[M_DT] = dt
        model, data = self._model, self._data
        J = pin.computeFrameJacobian(model, data, q, self._fid, self._lwa)
        oMf = pin.updateFramePlacement(model, data, self._fid)
        g = pin.computeGeneralizedGravity(model, data, q) if self.gravity_compensation else self._zeros
        c = pol._require_centred()
        gp, gR = self.goal_position, self.goal_rotation
        if ms[M_SETTLED]:
            new_p, new_R = gp, gR  # not written: the goal does not move
        else:
            new_p, new_R = np.empty(3), np.empty((3, 3))
        tau = np.empty(self.nq)
        code = _goal_step.update_step(
            pol._theta, pol._ints, pol._floats, c.offset, c.value, J, oMf.translation, oMf.rotation, qdot, g,
            self.rot_damping, self.rot_stiffness, self.joint_damping, gp, gR, self.target_position,
            self.target_rotation, new_p, new_R, self._v_ref, ms, self._tk, tau, self._aux,
        )
        if code == _goal_step.BAD_POTENTIAL:
            raise NonFiniteOutputError("update: the shaped potential at the new goal is not finite")
        if ms[M_MOVED] and not code:
            self.goal_position, self.goal_rotation = new_p, new_R
        return self._finish_torque(code, q, J, tau)

    # ------------------------------------------------------------------ numpy twin
    def _update_reference(self, q, qdot, dt) -> np.ndarray:
        """numpy twin of the compiled step (:func:`es_impedance.control.goal_step_kernel.update_step`), for
        policies the kernel does not serve and as the tests' reference: the goal and
        stiffness steps of :meth:`_advance` (the policy's numpy potential, Pinocchio's
        log3/exp3), the law of ``_step_reference``, the feed-forward payment and the credit
        through the :class:`EnergyTank` methods. dt already validated."""
        if not (np.isfinite(q).all() and np.isfinite(qdot).all()):
            raise NonFiniteOutputError("torque: the state is not finite; refusing to compute a torque")
        tank = self.tank
        cg = cs = cf = 0.0
        frac = 1.0
        v_ref = self._no_ff
        if not self._goal_settled or self.stiffness_scale != self.target_stiffness_scale:
            p, R = self.robot.forward_kinematics(q)
            frac, cg, cs = self._advance(p, R, dt)
            if self.feedforward and frac > 0.0 and self._v_ref.any():
                v_ref = self._v_ref
        tau = self._step_reference(q, qdot, v_ref)
        aux = self._aux
        ff = v_ref is not self._no_ff
        if tank is None:
            self._set_info(frac, cg, cs, 0.0, ff, 0.0)
            return tau
        if ff and aux[2] > 0.0:
            cf = float(aux[2]) * dt
            if not tank.withdraw(cf):
                cf, ff = 0.0, False
                tau = self._step_reference(q, qdot, self._no_ff)
        P = float(aux[1])
        credited = 0.0
        prev = self._p_prev
        if prev >= 0.0:
            credited = tank.fill_fraction * (P if P < prev else prev) * self._dt_prev
            tank.deposited += credited
            tank.deposit(credited)
        self._p_prev = P
        self._dt_prev = dt
        self._set_info(frac, cg, cs, cf, ff, credited)
        return tau

    def _shaped(self, x) -> float:
        """V_d(x) (J) by the policy's own (numpy) potential."""
        v = float(np.asarray(self.policy.potential(x)))
        if not math.isfinite(v):
            raise NonFiniteOutputError("update: the shaped potential at the new goal is not finite")
        return v

    def _rot_potential(self, R, goal_R) -> float:
        """k_rot |R - R*|_F^2 / 4 (J), at scale 1."""
        E = R - goal_R
        return 0.25 * self.rot_stiffness * float(np.sum(E * E))

    def _unscaled_potential(self, p, R, goal_p, goal_R) -> float:
        """V_d(p - p*) + k_rot |R - R*|_F^2 / 4 (J): the goal-dependent potential at scale 1."""
        return self._shaped(p - goal_p) + self._rot_potential(R, goal_R)

    def _advance(self, p, R, dt):
        """Goal and stiffness steps with the tool at (p, R) (module docstring, steps 1 and
        2), numpy twin of the first half of update_step. Sets the goal, the scale and
        self._v_ref; returns (goal fraction, goal cost, stiffness cost)."""
        tank = self.tank
        gp, gR = self.goal_position, self.goal_rotation
        ks = self.stiffness_scale
        frac, cost_g, cost_s = 1.0, 0.0, 0.0
        base = None
        if not self._goal_settled:
            dp = self.target_position - gp
            dist = float(math.sqrt(dp @ dp))
            lim = self.max_goal_speed * dt
            full_p = dist <= lim
            step_p = dp if full_p else dp * (lim / dist)
            # the target rotation is the goal's: no step (log3 of ~I is rounding noise)
            rot_moving = self._rot_moving and not np.array_equal(self.target_rotation, gR)
            if rot_moving:
                phi = pin.log3(self.target_rotation @ gR.T)
                ang = float(math.sqrt(phi @ phi))
                alim = self.max_goal_angular_speed * dt
                full_r = ang <= alim
                step_phi = phi if full_r else phi * (alim / ang)
                new_R = pin.exp3(step_phi) @ gR
            else:
                full_r, step_phi, new_R = True, self._no_ff[3:], gR
            new_p = gp + step_p
            if full_p and full_r:
                new_p, new_R = self.target_position.copy(), self.target_rotation.copy()
            if tank is not None:
                # the rotational potential only changes when the goal rotation moves
                rot0 = self._rot_potential(R, gR) if rot_moving else 0.0
                rot1 = self._rot_potential(R, new_R) if rot_moving else 0.0
                V0 = self._shaped(p - gp) + rot0
                base = self._shaped(p - new_p) + rot1
                cost_g = ks * (base - V0)
                if not tank.can_pay(cost_g):
                    frac = tank.energy / cost_g
                    full_p = full_r = False
                    if frac >= MIN_FRACTION:
                        new_p = gp + frac * step_p
                        new_R = pin.exp3(frac * step_phi) @ gR if rot_moving else gR
                        base = self._shaped(p - new_p) + (self._rot_potential(R, new_R) if rot_moving else 0.0)
                        cost_g = ks * (base - V0)
                    if frac < MIN_FRACTION or not tank.can_pay(cost_g):  # empty, or not convex along the rotation: stay
                        frac, cost_g, new_p, new_R, base = 0.0, 0.0, gp, gR, V0
                tank.withdraw(cost_g)
                if not rot_moving:
                    base = None  # the full potential (with V_rot) is computed below if the stiffness step needs it
            self._v_ref[:3] = (new_p - gp) / dt
            self._v_ref[3:] = (frac * step_phi) / dt
            self.goal_position, self.goal_rotation = new_p, new_R
            self._goal_settled = full_p and full_r
            if full_r:
                self._rot_moving = False
        else:
            self._v_ref[:] = 0.0
        kt = self.target_stiffness_scale
        if ks != kt:
            if tank is None:
                self.stiffness_scale = kt
            else:
                if base is None:
                    base = self._unscaled_potential(p, R, self.goal_position, self.goal_rotation)
                cost_s = (kt - ks) * base
                if tank.can_pay(cost_s):
                    self.stiffness_scale = kt
                else:
                    k_new = ks + tank.energy / base
                    cost_s = (k_new - ks) * base
                    self.stiffness_scale = k_new
                tank.withdraw(cost_s)
        return frac, cost_g, cost_s
