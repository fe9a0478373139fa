"""Goals and stiffness that move online, paid from an :class:`~es_impedance.control.tank.EnergyTank`.

The goal step of the controller (:func:`update`, over a
:class:`~es_impedance.control.model.ControllerModel` and its
:class:`~es_impedance.control.model.ControllerState`): it moves the goal towards its
target, changes the stiffness scale and runs the velocity feed-forward, keeping the
tank's books (the continuous-time argument, the storage H = V + T and the power flows
P_goal, P_stiff, P_ff it pays: :mod:`es_impedance.control.tank`).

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
and stiffness changes are outside the passivity argument (by default they still move at
the rate limits max_goal_speed, max_goal_angular_speed and max_stiffness_rate; with all
three inf, NO_RATE_LIMITS, ``set_goal`` jumps and ``set_stiffness_scale`` applies at
once); torque saturation, as for the fixed goal; and tracking:
when the tank is empty the goal waits, so a trajectory can lag behind its schedule.

Implementation. For the built-in policy networks, steps 1-4 and the law are ONE compiled
call per update (:func:`motion_step`, running
:func:`es_impedance.control.goal_step_kernel.update_step`; the goal rotation's log/exp are
its own, compared with Pinocchio's in the tests), reading and writing the state's motion
array and the tank's state array in place; other policies run the numpy twin
:func:`motion_step_reference` (Pinocchio log3/exp3, the policy's own potential and action,
the EnergyTank methods), which is also the reference the compiled step is tested against,
to 1e-12, step by step.

    update(model, state, q, qdot, dt) -> (tau, new_state)     pure (the state is copied)
    motion_step(model, state, ws, q, qdot, dt) -> tau          in place on ``state``
    set_goal(model, state, position, rotation=None)            in place: the target
    set_stiffness_scale(model, state, k)                       in place: the target scale
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from . import goal_step_kernel as gsk
from .goal_step_kernel import M_DT, M_KS, M_KT, M_MOVED, M_ROT_MOVING, M_SETTLED, MIN_FRACTION
from .law import rotation_potential
from .model import LWA, ControllerModel, Workspace, check_goal, check_period, check_state
from .state import ControllerState
from .step import finish_torque, kernel_inputs, law_step_reference
from .._validation import positive_float
from ..exceptions import InvalidInputError, NonFiniteOutputError

__all__ = ["update", "motion_step", "motion_step_reference", "advance_reference", "set_goal", "set_stiffness_scale"]

_F64 = np.dtype(np.float64)
_NO_STEP = np.zeros(3)


def update(model: ControllerModel, state: ControllerState, q, qdot, dt, workspace: Workspace | None = None):
    """The control step as a pure function: (tau (nq,) in N m, the new state) after
    advancing a copy of ``state``'s goal, stiffness scale and tank by dt (s, the control
    period the torque is held for) at joint positions q (rad) and velocities qdot (rad/s),
    validated. ``state`` itself (and its tank) is not changed."""
    q, qdot = check_state(model, q, qdot)
    new = state.copy()
    tau = motion_step(model, new, model.workspace() if workspace is None else workspace, q, qdot, dt)
    return tau, new


def motion_step(model: ControllerModel, state: ControllerState, ws: Workspace, q, qdot, dt) -> np.ndarray:
    """:func:`update` in place on ``state`` for q, qdot already float64 arrays (nq,) (a
    non-finite state still raises, in the kernel, before anything changes): one compiled
    call for built-in policies, else :func:`motion_step_reference`."""
    if not (type(dt) is float and 0.0 < dt < math.inf):
        dt = check_period(dt)
    if not model.uses_kernel:
        return motion_step_reference(model, state, ws, q, qdot, dt)
    ms = state.motion
    ms[M_DT] = dt
    pm, data, fid = ws.pin_model, ws.data, model.tool_frame_id
    J = pin.computeFrameJacobian(pm, data, q, fid, LWA)
    oMf = pin.updateFramePlacement(pm, data, fid)
    g = pin.computeGeneralizedGravity(pm, data, q) if model.gravity_compensation else ws.zeros
    theta, ints, floats, off, psi0 = kernel_inputs(model.policy)
    gp, gR = state.goal_position, state.goal_rotation
    if ms[M_SETTLED]:
        new_p, new_R = gp, gR  # not written: the goal does not move
    else:
        new_p, new_R = np.empty(3), np.empty((3, 3))
    tau = np.empty(model.nq)
    code = model.policy.compiled(gsk.update_step)(
        theta, ints, floats, off, psi0, J, oMf.translation, oMf.rotation, qdot, g, model.rot_damping,
        model.rot_stiffness, model.joint_damping, model.max_goal_speed, model.max_goal_angular_speed,
        model.max_stiffness_rate, model.feedforward, gp, gR, state.target_position, state.target_rotation, new_p,
        new_R, state.v_ref, ms, state.tank_array, tau, state.aux,
    )
    if code == gsk.BAD_POTENTIAL:
        raise NonFiniteOutputError("update: the shaped potential at the new goal is not finite")
    if ms[M_MOVED] and not code:
        state.goal_position, state.goal_rotation = new_p, new_R
    return finish_torque(model, code, q, J, tau)


# ---------------------------------------------------------------------- numpy twin
def motion_step_reference(model: ControllerModel, state: ControllerState, ws: Workspace, q, qdot,
                          dt: float) -> np.ndarray:
    """numpy twin of the compiled step (:func:`es_impedance.control.goal_step_kernel.update_step`),
    for policies the kernel does not serve and as the tests' reference: the goal and
    stiffness steps of :func:`advance_reference` (the policy's numpy potential,
    Pinocchio's log3/exp3), the law of :func:`~es_impedance.control.step.law_step_reference`,
    the feed-forward payment and the credit through the :class:`EnergyTank` methods. dt
    already validated; in place on ``state``."""
    if not (np.isfinite(q).all() and np.isfinite(qdot).all()):
        raise NonFiniteOutputError("torque: the state is not finite; refusing to compute a torque")
    tank = state.tank
    cg = cs = cf = 0.0
    frac = 1.0
    no_ff = ws.no_ff
    v_ref = no_ff
    if state.has_pending_target:
        p, R = model.robot.forward_kinematics(q)
        frac, cg, cs = advance_reference(model, state, p, R, dt)
        if model.feedforward and frac > 0.0 and state.v_ref.any():
            v_ref = state.v_ref
    aux = state.aux
    tau = law_step_reference(model, state, ws, q, qdot, v_ref, aux)
    ff = v_ref is not no_ff
    if tank is None:
        state.record(frac, cg, cs, 0.0, ff, 0.0)
        return tau
    if ff and aux[2] > 0.0:
        cf = float(aux[2]) * dt
        if not tank.withdraw(cf):
            cf, ff = 0.0, False
            tau = law_step_reference(model, state, ws, q, qdot, no_ff, aux)
    P = float(aux[1])
    credited = 0.0
    prev = state.previous_dissipation
    if prev >= 0.0:  # credit for the previous, completed period: the smaller of its end-point powers
        credited = tank.credit(P if P < prev else prev, state.previous_period)[0]
    state.previous_dissipation = P
    state.previous_period = dt
    state.record(frac, cg, cs, cf, ff, credited)
    return tau


def _shaped(model: ControllerModel, x) -> float:
    """V_d(x) (J) by the policy's own (numpy) potential."""
    v = float(np.asarray(model.policy.potential(x)))
    if not math.isfinite(v):
        raise NonFiniteOutputError("update: the shaped potential at the new goal is not finite")
    return v


def _rotational(model: ControllerModel, R, goal_R) -> float:
    """k_rot |R - R*|_F^2 / 4 (J), at scale 1."""
    return float(rotation_potential(R, goal_R, model.rot_stiffness))


def advance_reference(model: ControllerModel, state: ControllerState, p, R, dt):
    """Goal and stiffness steps with the tool at (p, R) (module docstring, steps 1 and 2),
    numpy twin of the first half of update_step, in place on ``state`` (goal, scale,
    v_ref, tank); returns (goal fraction, goal cost, stiffness cost)."""
    tank = state.tank
    gp, gR = state.goal_position, state.goal_rotation
    ks = state.stiffness_scale
    frac, cost_g, cost_s = 1.0, 0.0, 0.0
    base = None
    v_ref = state.v_ref
    if not state.goal_settled:
        dp = state.target_position - gp
        dist = float(math.sqrt(dp @ dp))
        lim = model.max_goal_speed * dt
        full_p = dist <= lim
        step_p = dp if full_p else dp * (lim / dist)
        # the target rotation is the goal's: no step (log3 of ~I is rounding noise)
        rot_moving = state.rot_moving and not np.array_equal(state.target_rotation, gR)
        if rot_moving:
            phi = pin.log3(state.target_rotation @ gR.T)
            ang = float(math.sqrt(phi @ phi))
            alim = model.max_goal_angular_speed * dt
            full_r = ang <= alim
            step_phi = phi if full_r else phi * (alim / ang)
            new_R = pin.exp3(step_phi) @ gR
        else:
            full_r, step_phi, new_R = True, _NO_STEP, gR
        new_p = gp + step_p
        if full_p and full_r:
            new_p, new_R = state.target_position.copy(), state.target_rotation.copy()
        if tank is not None:
            # the rotational potential only changes when the goal rotation moves
            rot0 = _rotational(model, R, gR) if rot_moving else 0.0
            rot1 = _rotational(model, R, new_R) if rot_moving else 0.0
            V0 = _shaped(model, p - gp) + rot0
            base = _shaped(model, p - new_p) + rot1
            cost_g = ks * (base - V0)
            if not tank.can_pay(cost_g):
                frac = tank.energy / cost_g
                full_p = full_r = False
                if frac >= MIN_FRACTION:
                    new_p = gp + frac * step_p
                    new_R = pin.exp3(frac * step_phi) @ gR if rot_moving else gR
                    base = _shaped(model, p - new_p) + (_rotational(model, R, new_R) if rot_moving else 0.0)
                    cost_g = ks * (base - V0)
                if frac < MIN_FRACTION or not tank.can_pay(cost_g):  # empty, or not convex along the rotation: stay
                    frac, cost_g, new_p, new_R, base = 0.0, 0.0, gp, gR, V0
            tank.withdraw(cost_g)
            if not rot_moving:
                base = None  # the full potential (with V_rot) is computed below if the stiffness step needs it
        v_ref[:3] = (new_p - gp) / dt
        v_ref[3:] = (frac * step_phi) / dt
        state.goal_position, state.goal_rotation = new_p, new_R
        state.goal_settled = full_p and full_r
        if full_r:
            state.rot_moving = False
    else:
        v_ref[:] = 0.0
    kt = state.target_stiffness_scale
    if ks != kt:
        slim = model.max_stiffness_rate * dt  # the rate-limited step towards the target scale
        kt = min(kt, ks + slim) if kt > ks else max(kt, ks - slim)
        if tank is None:
            state.stiffness_scale = kt
        else:
            if base is None:
                base = _shaped(model, p - state.goal_position) + _rotational(model, R, state.goal_rotation)
            cost_s = (kt - ks) * base
            if tank.can_pay(cost_s):
                state.stiffness_scale = kt
            else:
                k_new = ks + tank.energy / base
                cost_s = (k_new - ks) * base
                state.stiffness_scale = k_new
            tank.withdraw(cost_s)
    return frac, cost_g, cost_s


# ---------------------------------------------------------------------- targets
def set_goal(model: ControllerModel, state: ControllerState, position, rotation=None) -> None:
    """Set the goal pose p* (m, world frame) and R* (rotation matrix; default: keep the
    target orientation), in place on ``state``. Raises InvalidInputError if malformed or
    out of reach. With ``model.moves_gradually`` this sets the TARGET, which the goal
    step approaches; otherwise the goal jumps (not covered by the passivity guarantee)."""
    if type(position) is np.ndarray and position.shape == (3,) and position.dtype is _F64 and (
            rotation is None or (type(rotation) is np.ndarray and rotation.shape == (3, 3) and rotation.dtype is _F64)):
        # fast path for goals streamed at the control rate (float64 arrays): one compiled check
        R = state.target_rotation if rotation is None else rotation
        same = gsk.check_goal(position, R, state.goal_rotation, model.shoulder, model.reach)
        if same >= 0:
            p = position.copy()
            if rotation is not None:
                R = R.copy()
            if model.moves_gradually:
                ms = state.motion
                if same == 1:
                    ms[M_ROT_MOVING] = 1.0
                state.target_position, state.target_rotation = p, R
                ms[M_SETTLED] = 0.0
            else:
                state.set_goal_now(p, R)
            return
    p, R = check_goal(model, position, rotation, state.target_rotation)  # converts, or names what is wrong
    if model.moves_gradually:
        state.rot_moving = state.rot_moving or not np.array_equal(R, state.goal_rotation)
        state.target_position, state.target_rotation = p, R
        state.goal_settled = False
    else:
        state.set_goal_now(p, R)


def set_stiffness_scale(model: ControllerModel, state: ControllerState, k) -> None:
    """Scale k > 0 (finite) of the shaped potential V_d and the rotational stiffness (1: as
    learned), in place on ``state``: the target scale, which the goal step approaches at
    ``model.max_stiffness_rate`` (1/s), with a tank paid from (an increase) or returned to
    (a decrease) the tank as far as it pays; at once when the model does not move gradually
    (no tank, no finite limit; not covered by the guarantee).

    A scale k > 1 multiplies the stiffness in the sampled-data condition (the stiffness
    index a, which also holds the optional posture and limit terms: a conservative bound):
    it is refused when b + k a / 2 exceeds the bound at the model's rate
    (:meth:`~es_impedance.control.sampled_data.SampledDataMargin.max_stiffness_scale`);
    k <= 1 only lowers a and is always taken."""
    k = positive_float(k, "k")
    if not math.isfinite(k):
        raise InvalidInputError(f"k: expected a finite stiffness scale > 0, got {k!r}")
    margin = model.sampled_data
    if margin is not None and k > 1.0 and k > margin.max_stiffness_scale():
        raise InvalidInputError(
            f"k: a stiffness scale of {k:g} breaks the sampled-data condition at {margin.rate:g} Hz: "
            f"b + k a / 2 = {margin.damping_index:.3g} + {k:g} x {0.5 * margin.stiffness_index:.3g} > "
            f"{margin.bound:g}; the largest scale this controller holds is {max(margin.max_stiffness_scale(), 1.0):.3g} "
            f"(raise the rate, give the arm its rotor armature, or lower the gains)")
    ms = state.motion
    ms[M_KT] = k
    if not model.moves_gradually:
        ms[M_KS] = k
