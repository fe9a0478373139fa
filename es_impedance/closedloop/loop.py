"""The one closed loop of :func:`es_impedance.closedloop.simulate.simulate`: MuJoCo physics
(mj_step1 / mj_step2) with the controller sampled at its rate and its torque held,
environment forces at every physics step, and the energy ledger of each row (the maths:
the module docstring of :mod:`es_impedance.closedloop.simulate`).

:class:`LedgerLoop` runs it for fixed goals (``controller.torque``) and for moving goals,
stiffness and tank (``controller.update`` with optional schedules); :func:`controller_energy`
evaluates the controller's potential and dissipated power for all rows at once.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from ..control.law import rotation_potential
from ..exceptions import InvalidInputError, NonFiniteOutputError
from .passive import ToolEnvironment

__all__ = ["LedgerLoop", "controller_energy", "apply_goal", "INTEGRATORS", "INTEGRATOR_NAMES"]

#: integrators a run may select (besides the model's own)
INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
INTEGRATOR_NAMES = {int(v): k for k, v in INTEGRATORS.items()}
INTEGRATOR_NAMES[int(mujoco.mjtIntegrator.mjINT_RK4)] = "rk4"
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_RK4 = int(mujoco.mjtIntegrator.mjINT_RK4)


def controller_energy(controller, q, qdot, P, R, V6, goals=None):
    """Controller potential V_ctrl (n,) and dissipated power P_ctrl (n,) at n states.

    ``goals``: None (the controller's current goal and stiffness scale, a fixed-goal run)
    or (goal positions (n, 3), goal rotations (n, 3, 3), scales (n,), feed-forward
    references (n, 6)) per row (a moving-goal run of a CartesianESController: its stock
    potential and dissipation relative to each row's goal). For a CartesianESController
    whose potential_energy / dissipation are not overridden, the batched pieces
    (the policy's potential in one call for all rows,
    :func:`~es_impedance.control.law.rotation_potential`, joint_potential, dissipation_at)
    are used; a fixed-goal run honours overrides (rotational_potential row by row, or the
    controller's own potential_energy / dissipation row by row).
    """
    from ..control.controller import CartesianESController

    n = q.shape[0]
    cls = type(controller)
    is_cart = isinstance(controller, CartesianESController)
    moving = goals is not None
    if moving:
        gp, gR, ks, v_ref = goals
    elif is_cart:
        gp, gR, ks, v_ref = controller.goal_position, controller.goal_rotation, controller.stiffness_scale, None
    if is_cart and (moving or cls.potential_energy is CartesianESController.potential_energy):
        V = ks * np.asarray(controller.policy.potential(P - gp), dtype=np.float64).reshape(n)
        if moving or cls.rotational_potential is CartesianESController.rotational_potential:
            V = V + rotation_potential(R, gR, ks * controller.rot_stiffness)
        else:
            V = V + np.array([float(controller.rotational_potential(R[i])) for i in range(n)])
        V = V + controller.joint_potential(q)
    else:
        V = np.array([float(controller.potential_energy(q[i])) for i in range(n)])
    if is_cart and (moving or cls.dissipation is CartesianESController.dissipation):
        Pc = np.asarray(controller.dissipation_at(qdot, V6, v_ref), dtype=np.float64)
    else:
        Pc = np.array([float(controller.dissipation(q[i], qdot[i])) for i in range(n)])
    if not (np.isfinite(V).all() and np.isfinite(Pc).all()):
        raise NonFiniteOutputError("simulate: the controller's potential or dissipation became non-finite")
    return V, Pc


def apply_goal(controller, value) -> None:
    """Feed a goal schedule's value (position, (position, rotation) or None) to set_goal."""
    if value is None:
        return
    if isinstance(value, tuple) and len(value) == 2:
        controller.set_goal(value[0], value[1])
    else:
        controller.set_goal(value)


_CHUNK = 200  # physics steps per batched energy evaluation


class LedgerLoop:
    """One closed loop's settings (as :func:`~es_impedance.closedloop.simulate.simulate`'s
    arguments, validated there; ``moving``: step the controller with ``update`` and the
    schedules instead of ``torque``); :meth:`run` runs it at a physics timestep and returns
    the :class:`~es_impedance.closedloop.simulate.Trajectory` fields of the run."""

    def __init__(self, controller, robot, env: ToolEnvironment, scene, q0, qdot0, duration, period, integrator,
                 stop_gain, goal, stiffness, moving: bool) -> None:
        self.controller, self.robot, self.env, self.scene = controller, robot, env, scene
        self.q0, self.qdot0, self.duration, self.period = q0, qdot0, duration, period
        self.integrator, self.stop_gain, self.goal, self.stiffness, self.moving = (integrator, stop_gain, goal,
                                                                                  stiffness, moving)

    def run(self, timestep: float, record_every: int = 1, with_storage: bool = True) -> dict:
        controller, robot, env, scene, moving = self.controller, self.robot, self.env, self.scene, self.moving
        period, stop_gain, goal, stiffness = self.period, self.stop_gain, self.goal, self.stiffness
        m = copy.copy(scene.mj_model)
        m.opt.timestep = timestep
        if self.integrator is not None:
            m.opt.integrator = INTEGRATORS[self.integrator]
        if int(m.opt.integrator) == _RK4:
            raise InvalidInputError(
                "integrator: the model uses RK4, which mj_step1/mj_step2 do not support; pass integrator='implicitfast'"
            )
        d = mujoco.MjData(m)
        d.qpos[:] = self.q0
        d.qvel[:] = self.qdot0
        nq = robot.nq
        substeps = int(round(period / timestep))
        nsteps = int(round(self.duration / timestep))
        site = scene.tool_site_id
        forces = env.force_elements
        damping = m.dof_damping.copy()
        limits = getattr(controller, "torque_limits", None)
        act_lo, act_hi = np.asarray(robot.torque_lower), np.asarray(robot.torque_upper)

        N = nsteps + 1
        Q = np.zeros((N, nq)); QD = np.zeros((N, nq)); TAU = np.zeros((N, nq))
        P = np.zeros((N, 3)); R = np.zeros((N, 3, 3)); V6 = np.zeros((N, 6))
        KE = np.zeros(N); UPL = np.zeros(N); UENV = np.zeros(N); PENV = np.zeros(N); PJ = np.zeros(N)
        WC = np.zeros(N); VC = np.zeros(N); PC = np.zeros(N); T = np.zeros(N)
        TC = np.zeros((N, nq))  # tau(q_k, qdot_k), the law evaluated at every physics step (fixed goal)
        if moving:  # the goal, target, scale and feed-forward of each row's control period
            GP = np.zeros((N, 3)); GR = np.zeros((N, 3, 3)); TP = np.zeros((N, 3)); KS = np.zeros(N)
            VREF = np.zeros((N, 6))
            tank = controller.tank
            v_ref = np.zeros(6)
            last_goal = controller.goal_position.copy()
        max_step = 0.0
        jac = np.zeros((6, m.nv))
        Mv = np.zeros(m.nv)
        tau = np.zeros(nq)
        work_c = 0.0
        saturation = exceed = contact_steps = 0
        stopped, reason = False, ""
        warn0 = d.warning[_BADQACC].number
        done = 0  # rows whose controller energy is evaluated
        end = N
        for k in range(N):
            mujoco.mj_step1(m, d)
            q, qdot = d.qpos.copy(), d.qvel.copy()
            if k % substeps == 0 and k < nsteps:
                if moving:
                    t = k * timestep
                    if goal is not None:
                        apply_goal(controller, goal(t))
                    if stiffness is not None:
                        kk = stiffness(t)
                        if kk is not None:
                            controller.set_stiffness_scale(kk)
                    tau = np.asarray(controller.update(q, qdot, period), dtype=np.float64)
                    v_ref = controller.state.v_ref.copy() if controller.last_update.feedforward else np.zeros(6)
                    if k:
                        max_step = max(max_step, float(np.linalg.norm(controller.goal_position - last_goal)))
                    last_goal = controller.goal_position.copy()
                else:
                    tau = np.asarray(controller.torque(q, qdot), dtype=np.float64)
                if tau.shape != (nq,) or not np.isfinite(tau).all():
                    raise NonFiniteOutputError(
                        f"simulate: the controller returned a non-finite or malformed torque {tau!r} at "
                        f"t = {k * timestep:.6g} s; stopping the run"
                    )
                if limits is not None and np.any((tau <= limits[0]) | (tau >= limits[1])):
                    saturation += 1
                if np.any((tau < act_lo) | (tau > act_hi)):
                    exceed += 1
                TC[k] = tau
            elif not moving:
                TC[k] = np.asarray(controller.torque(q, qdot), dtype=np.float64)
                if not np.isfinite(TC[k]).all():
                    raise NonFiniteOutputError(
                        f"simulate: the controller returned a non-finite torque at t = {k * timestep:.6g} s; stopping the run")
            p = d.site_xpos[site]
            mujoco.mj_jacSite(m, d, jac[:3], jac[3:], site)
            v6 = jac @ qdot
            f_env = np.zeros(3)
            for e in forces:
                f_env += e.force(p, v6[:3])
                UENV[k] += e.energy(p)
                PENV[k] += e.dissipation(p, v6[:3])
            mujoco.mj_mulM(m, d, Mv, qdot)
            KE[k] = 0.5 * float(qdot @ Mv)
            UPL[k] = scene.payload_energy(d)
            PJ[k] = float(qdot @ (damping * qdot))
            Q[k], QD[k], TAU[k], P[k], V6[k], WC[k] = q, qdot, tau, p, v6, work_c
            R[k] = d.site_xmat[site].reshape(3, 3)
            if moving:
                GP[k], GR[k], TP[k] = controller.goal_position, controller.goal_rotation, controller.target_position
                KS[k], VREF[k] = controller.stiffness_scale, v_ref
                T[k] = 0.0 if tank is None else tank.energy
            if scene.obstacle_geom_ids and scene.robot_contacts(d):
                contact_steps += 1
            if (k + 1 - done >= _CHUNK or k == nsteps) and (stop_gain is not None or k == nsteps):
                rows = slice(done, k + 1)
                goals = (GP[rows], GR[rows], KS[rows], VREF[rows]) if moving else None
                VC[rows], PC[rows] = controller_energy(controller, Q[rows], QD[rows], P[rows], R[rows], V6[rows], goals)
                if stop_gain is not None:
                    H = VC[rows] + KE[rows] + UPL[rows] + UENV[rows] + T[rows]
                    H0 = VC[0] + KE[0] + UPL[0] + UENV[0] + T[0]
                    over = np.flatnonzero(H - H0 > stop_gain)
                    if over.size:
                        end = done + int(over[0]) + 1
                        stopped, reason = True, f"H(t) - H(0) exceeded {stop_gain:g} J at t = {(end - 1) * timestep:.6g} s"
                        break
                done = k + 1
            if k == nsteps:
                break
            d.qfrc_applied[:] = tau + jac[:3].T @ f_env
            mujoco.mj_step2(m, d)
            if (d.warning[_BADQACC].number != warn0 or not np.isfinite(d.qpos).all()
                    or not np.isfinite(d.qvel).all()):
                raise NonFiniteOutputError(
                    f"simulate: the state became non-finite (or MuJoCo reported a bad acceleration) at "
                    f"t = {(k + 1) * timestep:.6g} s; the closed loop diverged. Stopping the run"
                )
            work_c += timestep * float(d.qfrc_constraint @ d.qvel)

        sl = slice(0, end)
        power = np.stack([PC[sl], PJ[sl], PENV[sl]])
        cum = np.zeros((4, end))
        cum[:3, 1:] = np.cumsum(0.5 * timestep * (power[:, 1:] + power[:, :-1]), axis=1)
        if not moving:
            # zero-order-hold work over step k (torque TAU[k] held): trapezoid of qdot . (TAU[k] - tau(q, qdot))
            held = TAU[:end - 1]
            left = np.einsum("ni,ni->n", QD[:end - 1], held - TC[:end - 1])
            right = np.einsum("ni,ni->n", QD[1:end], held - TC[1:end])
            cum[3, 1:] = np.cumsum(0.5 * timestep * (left + right))
        H = VC[sl] + KE[sl] + UPL[sl] + UENV[sl] + T[sl]
        if not np.isfinite(H).all():
            raise NonFiniteOutputError("simulate: the energy ledger became non-finite")
        rows = slice(0, end, record_every)
        Pr, Rr = P[rows], R[rows]
        if moving:
            goal_p, goal_R, target_p, scale = GP[rows], GR[rows], TP[rows].copy(), KS[rows].copy()
        else:
            goal_p = getattr(controller, "goal_position", None)
            goal_R = getattr(controller, "goal_rotation", None)
            target_p = getattr(controller, "target_position", None)
            scale = getattr(controller, "stiffness_scale", None)
        pos_err = np.linalg.norm(Pr - goal_p, axis=1) if goal_p is not None else np.zeros(len(Pr))
        if goal_R is not None:
            c = np.clip(0.5 * (np.einsum("nij,nij->n" if moving else "nij,ij->n", Rr, goal_R) - 1.0), -1.0, 1.0)
            rot_err = np.arccos(c)
        else:
            rot_err = np.zeros(len(Pr))
        if with_storage and scene.payload_body_id < 0:
            # without payload MuJoCo's M is the nominal one (the loader checks them equal to 1e-9)
            storage = VC[rows] + KE[rows]
        elif with_storage and hasattr(robot, "mass_matrix"):
            qr, qdr = Q[rows], QD[rows]
            ke_nom = np.array([0.5 * float(v @ robot.mass_matrix(x) @ v) for x, v in zip(qr, qdr)])
            storage = VC[rows] + ke_nom
        else:
            storage = VC[rows].copy()
        dissipated = cum[:3].sum(axis=0)
        residual = H - H[0] + dissipated
        n = len(Pr)
        return {
            "times": np.arange(end)[rows] * timestep,
            "q": Q[rows].copy(), "qdot": QD[rows].copy(), "tau": TAU[rows].copy(), "tool_position": Pr.copy(),
            "position_error": pos_err, "orientation_error": rot_err, "storage": storage,
            "controller_potential": VC[rows].copy(), "kinetic_energy": KE[rows].copy(),
            "payload_energy": UPL[rows].copy(), "environment_energy": UENV[rows].copy(),
            "dissipated": dissipated[rows], "dissipated_controller": cum[0][rows], "dissipated_joint": cum[1][rows],
            "dissipated_environment": cum[2][rows], "constraint_work": WC[rows].copy(), "ledger": H[rows],
            "residual": residual[rows], "sampling_work": cum[3][rows],
            "unaccounted": (residual - WC[sl] - cum[3])[rows],
            "substeps": substeps,
            "integrator": INTEGRATOR_NAMES.get(int(m.opt.integrator), str(m.opt.integrator)),
            "saturation_events": saturation, "actuator_limit_exceedances": exceed, "contact_steps": contact_steps,
            "stopped_early": stopped, "stop_reason": reason,
            "goal_position": None if goal_p is None else np.array(np.broadcast_to(goal_p, (n, 3))),
            "target_position": None if target_p is None else np.array(np.broadcast_to(target_p, (n, 3))),
            "stiffness_scale": None if scale is None else np.array(np.broadcast_to(scale, (n,)), dtype=np.float64),
            "tank_energy": T[rows].copy() if moving else None,
            "max_goal_speed": max_step / period,
        }
