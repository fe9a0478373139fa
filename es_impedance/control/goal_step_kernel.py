"""Compiled (numba) goal step of the Cartesian ES controller with an energy tank: ONE call
per :meth:`~es_impedance.control.controller.CartesianESController.update` advances the goal at its
speed limits (translation, geodesic rotation), pays the exact potential changes of the goal
and stiffness moves from the tank (with the partial step s = T / dV re-checked), runs the
law (:func:`es_impedance.control.law_kernel.cartesian_step_into`, its one compiled
implementation), pays the feed-forward power and credits the tank (the math:
:mod:`es_impedance.control.goal_motion`'s module docstring). Its numpy twin, the reference
the tests compare it with, is :func:`es_impedance.control.goal_motion.motion_step_reference`
(and the EnergyTank methods for :func:`tank_withdraw` / :func:`tank_deposit`).

Over 400 lines on purpose: :func:`update_step` is one kernel (the whole control step in one
compiled call, which is what keeps ``update`` within 1.3x of ``torque``), and the small
kernels it calls (tank payments, rotation log/exp) belong next to it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..policy.kernel import BAD_V, BAD_X, scratch, shaped_potential_at
from .law_kernel import cartesian_step_into, rotation_potential

__all__ = ["update_step", "check_goal", "tank_deposit", "tank_withdraw", "exp3", "log3", "M_SIZE", "T_SIZE",
           "ROUNDING", "MIN_FRACTION", "BAD_POTENTIAL"]

# ---------------------------------------------------------------------- the goal step
# One compiled call per CartesianESController.update: the speed-limited goal advance, the
# exact payments from the energy tank, the law and the tank credit (es_impedance.control.goal_motion's
# module docstring, steps 1-4). Its numpy twin is goal_motion.motion_step_reference.

#: slots of the motion-state array ``ms`` (float64, ControllerState.motion) that update_step
#: reads and writes: stiffness scale and its target, goal settled / rotation moving flags,
#: the period of this step, the previous step's dissipated power and period, and what the
#: step did (UpdateInfo: fraction, costs, feed-forward on, credit; whether the goal moved)
(M_KS, M_KT, M_SETTLED, M_ROT_MOVING, M_DT, M_P_PREV, M_DT_PREV,
 M_FRAC, M_COST_G, M_COST_S, M_COST_F, M_FF_ON, M_CREDIT, M_MOVED) = range(14)
M_SIZE = 14
#: slots of an EnergyTank's state array ``tk`` (float64; J, but the fill fraction and the count)
T_ENERGY, T_CAPACITY, T_FILL, T_DEPOSITED, T_WITHDRAWN, T_RETURNED, T_SPILLED, T_REFUSED = range(8)
T_SIZE = 8
#: rounding allowance (J): a withdrawal that overdraws by less than this empties the tank
ROUNDING = 1e-12
#: goal-step fractions below this are not taken (the tank is as good as empty)
MIN_FRACTION = 1e-9
BAD_POTENTIAL = 5  # update_step: the shaped potential at a goal is not finite


@njit(cache=True)
def tank_deposit(tk, joules):
    """Add joules (>= 0) to the tank; what exceeds the capacity spills."""
    e = tk[T_ENERGY] + joules
    if e > tk[T_CAPACITY]:
        tk[T_SPILLED] += e - tk[T_CAPACITY]
        tk[T_ENERGY] = tk[T_CAPACITY]
    else:
        tk[T_ENERGY] = e


@njit(cache=True)
def tank_withdraw(tk, joules):
    """EnergyTank.withdraw: pay joules (a negative amount is returned); False (nothing
    paid, one refusal counted) when the tank holds less than joules - ROUNDING."""
    if joules <= 0.0:
        tk[T_RETURNED] -= joules
        tank_deposit(tk, -joules)
        return True
    if joules > tk[T_ENERGY] + ROUNDING:
        tk[T_REFUSED] += 1.0
        return False
    tk[T_WITHDRAWN] += joules
    e = tk[T_ENERGY] - joules
    tk[T_ENERGY] = e if e > 0.0 else 0.0
    return True


@njit(cache=True)
def exp3(phi, out):
    """out (3, 3) = exp(hat(phi)) (Rodrigues), phi (3,) in rad."""
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if t2 < 1e-8:  # |phi| < 1e-4: Taylor series to t^4 (error < 1e-20)
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
        b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0)
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        h = math.sin(0.5 * t) / t
        b = 2.0 * h * h  # (1 - cos t) / t^2 without cancellation
    # exp = I + a K + b K^2, K^2 = phi phi^T - t2 I
    c = 1.0 - b * t2
    for i in range(3):
        for j in range(3):
            out[i, j] = b * phi[i] * phi[j]
        out[i, i] += c
    out[0, 1] -= a * phi[2]
    out[1, 0] += a * phi[2]
    out[0, 2] += a * phi[1]
    out[2, 0] -= a * phi[1]
    out[1, 2] -= a * phi[0]
    out[2, 1] += a * phi[0]


@njit(cache=True)
def log3(M, phi):
    """phi (3,) = log(M) of a rotation matrix M (3, 3): the rotation vector, |phi| in [0, pi]."""
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # sin(theta)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)  # cos(theta)
    theta = math.atan2(s, c)
    if c > -0.9:  # theta < 154 deg: the antisymmetric part is well conditioned
        f = theta / s if s > 1e-12 else 1.0 + s * s / 6.0
        phi[0] = f * v0
        phi[1] = f * v1
        phi[2] = f * v2
        return
    # near pi: the axis from the symmetric part (M + M^T) / 2 = c I + (1 - c) n n^T
    k = 0
    if M[1, 1] > M[k, k]:
        k = 1
    if M[2, 2] > M[k, k]:
        k = 2
    d = 1.0 - c
    nk = math.sqrt(max(M[k, k] - c, 0.0) / d)
    n = np.empty(3)
    for i in range(3):
        n[i] = nk if i == k else (M[i, k] + M[k, i]) / (2.0 * d * nk)
    if n[0] * v0 + n[1] * v1 + n[2] * v2 < 0.0:  # sin(theta) n = v
        nk = -1.0
    else:
        nk = 1.0
    nrm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    for i in range(3):
        phi[i] = nk * theta * n[i] / nrm


@njit(cache=True)
def _matmul3(A, B, out, transpose_b):
    """out = A B (transpose_b: A B^T) for (3, 3) matrices."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += A[i, k] * (B[j, k] if transpose_b else B[k, j])
            out[i, j] = s


@njit(cache=True)
def update_step(theta, I, F, off, psi0, J, p, R, qdot, g, Drot, krot, Dq, vmax, wmax, smax, feedforward,
                goal_p, goal_R, target_p, target_R, new_p, new_R, v_ref, ms, tk, out, aux):
    """One control step with a moving goal, a stiffness scale and an energy tank (the
    module docstring of es_impedance.control.goal_motion, steps 1-4), then the law (cartesian_step).

    The tool is at (p, R) with Jacobian J at the measured state; the goal (goal_p, goal_R)
    moves towards (target_p, target_R) by at most vmax dt m and wmax dt rad (geodesic;
    vmax in m/s, wmax in rad/s, dt = ms[M_DT] in s). With a tank (tk the EnergyTank's state
    array; an empty array: no tank) the step costs the EXACT change of the scaled potential
    at (p, R),

        dV = ks (V_d(p - p*') + [k_rot |R - R*'|^2 / 4] - V_d(p - p*) - [k_rot |R - R*|^2 / 4])

    (the bracket only while the goal rotation moves), withdrawn from tk (a negative dV is
    returned). If the tank holds less, the goal moves the fraction s = T / dV of the step,
    whose cost is evaluated again and the step dropped (s = 0) if it still exceeds T. Then
    the scale moves towards ms[M_KT] by at most smax dt, paying (k' - ks) (V_d + k_rot V_rot)
    at the new goal (as far as the tank pays). The law runs at the new goal and scale, with the goal's
    velocity as feed-forward when ``feedforward`` (v_ref, (6,), written here while the
    goal moves); its sampled injected energy max(P_ff, 0) dt is withdrawn, and without it
    the law runs again with no feed-forward. Last the tank is credited
    fill min(P_diss(previous), P_diss(now)) dt(previous).

    new_p (3,), new_R (3, 3) receive the new goal when ms[M_MOVED] is set on return (only
    when the goal was not settled). ms and tk are updated in place; out (nq,) receives tau,
    aux (4,) the bookkeeping of cartesian_step. Returns 0, the codes of cartesian_step
    (1, 2 for a non-finite tool pose/velocity, checked before any state changes) or
    BAD_POTENTIAL.
    """
    nq = qdot.shape[0]
    for i in range(3):
        if not math.isfinite(p[i]):
            return BAD_X
        for j in range(3):
            if not math.isfinite(R[i, j]):
                return BAD_X
    for j in range(nq):
        if not math.isfinite(qdot[j]):
            return BAD_V
    pre, z, lam, lam2, xe, h1, h2, Lm = scratch(I)
    x = np.empty(3)
    xd = np.empty(3)
    u = np.empty(3)
    w = np.empty(3)
    m = np.empty(3)
    Me = np.empty((3, 3))
    zero6 = np.zeros(6)
    dt = ms[M_DT]
    tank = tk.shape[0] != 0
    ks = ms[M_KS]
    kt = ms[M_KT]
    settled = ms[M_SETTLED] != 0.0
    frac = 1.0
    cost_g = 0.0
    cost_s = 0.0
    use_ff = False
    gp = goal_p
    gR = goal_R
    ms[M_MOVED] = 0.0
    if not settled or ks != kt:
        base = 0.0
        base_known = False
        if not settled:
            rot_moving = ms[M_ROT_MOVING] != 0.0
            dist = 0.0
            for i in range(3):
                d = target_p[i] - gp[i]
                x[i] = d  # the full translation dp
                dist += d * d
            dist = math.sqrt(dist)
            lim = vmax * dt
            full_p = dist <= lim
            step_p = xd  # the speed-limited translation
            for i in range(3):
                step_p[i] = x[i] if full_p else x[i] * (lim / dist)
            step_phi = w
            full_r = True
            if rot_moving:
                same = True  # the target rotation is the goal's: no step (log3 of ~I is rounding noise)
                for i in range(3):
                    for j in range(3):
                        if target_R[i, j] != gR[i, j]:
                            same = False
                rot_moving = not same
            if rot_moving:
                _matmul3(target_R, gR, Me, True)
                log3(Me, step_phi)
                ang = math.sqrt(step_phi[0] ** 2 + step_phi[1] ** 2 + step_phi[2] ** 2)
                alim = wmax * dt
                full_r = ang <= alim
                if not full_r:
                    for i in range(3):
                        step_phi[i] *= alim / ang
                exp3(step_phi, Me)
                _matmul3(Me, gR, new_R, False)
            else:
                for i in range(3):
                    step_phi[i] = 0.0
                    for j in range(3):
                        new_R[i, j] = gR[i, j]
            if full_p and full_r:
                for i in range(3):
                    new_p[i] = target_p[i]
                    for j in range(3):
                        new_R[i, j] = target_R[i, j]
            else:
                for i in range(3):
                    new_p[i] = gp[i] + step_p[i]
            if tank:
                T = tk[T_ENERGY]
                for i in range(3):
                    u[i] = p[i] - gp[i]
                v0 = shaped_potential_at(theta, I, F, off, psi0, u, pre, z, xe)
                for i in range(3):
                    u[i] = p[i] - new_p[i]
                base = shaped_potential_at(theta, I, F, off, psi0, u, pre, z, xe)
                if not (math.isfinite(v0) and math.isfinite(base)):
                    return BAD_POTENTIAL
                if rot_moving:
                    v0 += rotation_potential(R, gR, krot)
                    base += rotation_potential(R, new_R, krot)
                cost_g = ks * (base - v0)
                if cost_g > T + ROUNDING:
                    frac = T / cost_g
                    full_p = False
                    full_r = False
                    if frac >= MIN_FRACTION:  # the fraction s of the step, re-evaluated exactly
                        for i in range(3):
                            new_p[i] = gp[i] + frac * step_p[i]
                            u[i] = p[i] - new_p[i]
                        base = shaped_potential_at(theta, I, F, off, psi0, u, pre, z, xe)
                        if not math.isfinite(base):
                            return BAD_POTENTIAL
                        if rot_moving:
                            for i in range(3):
                                m[i] = frac * step_phi[i]
                            exp3(m, Me)
                            _matmul3(Me, gR, new_R, False)
                            base += rotation_potential(R, new_R, krot)
                        cost_g = ks * (base - v0)
                    if frac < MIN_FRACTION or cost_g > T + ROUNDING:  # empty, or not convex along the rotation
                        frac = 0.0
                        cost_g = 0.0
                        base = v0
                        for i in range(3):
                            new_p[i] = gp[i]
                            for j in range(3):
                                new_R[i, j] = gR[i, j]
                tank_withdraw(tk, cost_g)
                base_known = rot_moving
            for i in range(3):
                v_ref[i] = (new_p[i] - gp[i]) / dt
                v_ref[3 + i] = (frac * step_phi[i]) / dt
            gp = new_p
            gR = new_R
            ms[M_MOVED] = 1.0
            ms[M_SETTLED] = 1.0 if (full_p and full_r) else 0.0
            if full_r:
                ms[M_ROT_MOVING] = 0.0
        else:
            for i in range(6):
                v_ref[i] = 0.0
        if ks != kt:
            slim = smax * dt
            if kt - ks > slim:  # the rate-limited step towards the target scale
                kt = ks + slim
            elif ks - kt > slim:
                kt = ks - slim
            if not tank:
                ks = kt
            else:
                if not base_known:
                    for i in range(3):
                        u[i] = p[i] - gp[i]
                    base = shaped_potential_at(theta, I, F, off, psi0, u, pre, z, xe)
                    if not math.isfinite(base):
                        return BAD_POTENTIAL
                    base += rotation_potential(R, gR, krot)
                cost_s = (kt - ks) * base
                if cost_s <= tk[T_ENERGY] + ROUNDING:
                    ks = kt
                else:
                    k_new = ks + tk[T_ENERGY] / base
                    cost_s = (k_new - ks) * base
                    ks = k_new
                tank_withdraw(tk, cost_s)
            ms[M_KS] = ks
        if feedforward and frac > 0.0:
            for i in range(6):
                if v_ref[i] != 0.0:
                    use_ff = True
    vr = v_ref if use_ff else zero6
    code = cartesian_step_into(theta, I, F, off, psi0, J, p, R, qdot, g, gp, gR, Drot, krot, Dq, ks, vr, out, aux,
                               x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm)
    if code != 0:
        return code
    cost_f = 0.0
    credit = 0.0
    if tank:
        if use_ff and aux[2] > 0.0:
            cost_f = aux[2] * dt
            if not tank_withdraw(tk, cost_f):
                cost_f = 0.0
                use_ff = False
                code = cartesian_step_into(theta, I, F, off, psi0, J, p, R, qdot, g, gp, gR, Drot, krot, Dq, ks, zero6,
                                           out, aux, x, xd, u, w, m, pre, z, lam, lam2, xe, h1, h2, Lm)
                if code != 0:
                    return code
        P = aux[1]
        prev = ms[M_P_PREV]
        if prev >= 0.0:
            credit = tk[T_FILL] * (P if P < prev else prev) * ms[M_DT_PREV]
            tk[T_DEPOSITED] += credit
            tank_deposit(tk, credit)
        ms[M_P_PREV] = P
        ms[M_DT_PREV] = dt
    ms[M_FRAC] = frac
    ms[M_COST_G] = cost_g
    ms[M_COST_S] = cost_s
    ms[M_COST_F] = cost_f
    ms[M_FF_ON] = 1.0 if use_ff else 0.0
    ms[M_CREDIT] = credit
    return 0


@njit(cache=True)
def check_goal(p, R, goal_R, shoulder, reach):
    """Fast check of a goal pose for set_goal: 0 when p (3,) is finite and within ``reach``
    (m) of ``shoulder`` and R (3, 3) is a rotation (orthonormal to 1e-6, det > 0) equal to
    goal_R; 1 the same but R != goal_R; -1 otherwise (the caller's full check then names
    what is wrong)."""
    d = 0.0
    for i in range(3):
        if not math.isfinite(p[i]):
            return -1
        e = p[i] - shoulder[i]
        d += e * e
    if math.sqrt(d) > reach:
        return -1
    for i in range(3):
        for j in range(3):
            if not math.isfinite(R[i, j]):
                return -1
            s = 0.0
            for k in range(3):
                s += R[k, i] * R[k, j]
            if abs(s - (1.0 if i == j else 0.0)) > 1e-6:
                return -1
    det = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
           + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    if det < 0.0:
        return -1
    for i in range(3):
        for j in range(3):
            if R[i, j] != goal_R[i, j]:
                return 1
    return 0


# the names these kernels had before they were public (kept for old callers and tests)
_exp3, _log3, _tank_deposit, _tank_withdraw = exp3, log3, tank_deposit, tank_withdraw
