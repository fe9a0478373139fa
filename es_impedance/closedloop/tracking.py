"""Closed-loop MuJoCo runs of a controller whose goal and stiffness move, with the tank ledger.

:func:`simulate_tracking` runs a :class:`~es_impedance.control.controller.CartesianESController` on its
robot in MuJoCo (gravity on). At every control sample t_k = k / rate it feeds the schedules
(``goal(t) -> position`` or ``(position, rotation)`` passed to ``set_goal``; ``stiffness(t)
-> k`` passed to ``set_stiffness_scale``), calls ``update(q, qdot, 1 / rate)`` and holds the
torque over the physics substeps (zero-order hold). Environment forces (springs, walls of
:mod:`es_impedance.closedloop.passive`) act at every physics step; rigid obstacles through MuJoCo's
contacts.

Ledger (J), one row per physics step, the goal, scale and tank as they are after the
update of the current control period:

    H(t) = k V_d(p - p*(t)) + k V_rot(R; R*(t)) [+ V_joint(q)] + KE + U_payload + U_env + T(t)

(KE from MuJoCo's mass matrix, U_payload the payload's gravitational energy, U_env the
environment's stored energy, T the tank; without a tank T = 0). The environment is passive
and inside H, so the claim of :mod:`es_impedance.control.tank`, H(t) <= H(0) + integral qdot^T
tau_ext, becomes H(t) <= H(0) up to the integrator's error, which is estimated as in
:func:`es_impedance.closedloop.simulate.simulate`: the run is repeated at half the physics timestep
(same control rate and schedules) and err(t) = 2 max_{s <= t} |H_dt(s) - H_dt/2(s)|;

    margin = min_t [H(0) + err(t) - H(t)]    (>= 0: the ledger holds; also on the fine run)

The controller's motion state (goal, target, scale, tank) is restored before each run, so
the two runs and the caller see the same start.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Callable

import mujoco
import numpy as np

from .._validation import positive_float
from .passive import as_environment, build_scene
from ..exceptions import InvalidInputError, NonFiniteOutputError
from .simulate import _BADQACC, default_timestep

__all__ = ["TrackingRun", "simulate_tracking", "natural_frequency"]


@dataclass
class TrackingRun:
    """One run (arrays with one row per recorded physics step; SI units, energies in J)."""

    times: np.ndarray
    tool_position: np.ndarray  # (N, 3) m
    goal_position: np.ndarray  # (N, 3) the goal the law used
    target_position: np.ndarray  # (N, 3) the schedule's target
    stiffness_scale: np.ndarray  # (N,)
    tank_energy: np.ndarray  # (N,) J (0 without a tank)
    ledger: np.ndarray  # (N,) H(t)
    dissipated: np.ndarray  # (N,) cumulative energy removed by the controller's, the joints' and the environment's dampers (J)
    error_estimate: float  # err(T) (J)
    margin: float  # min_t H(0) + err(t) - H(t) (J)
    refined_margin: float | None  # the same on the half-timestep run
    max_goal_speed: float  # largest goal displacement per control period / period (m/s)
    min_tank_energy: float  # J
    rate: float
    timestep: float
    duration: float

    @property
    def worst_margin(self) -> float:
        return float(self.margin if self.refined_margin is None else min(self.margin, self.refined_margin))

    @property
    def ledger_holds(self) -> bool:
        return self.worst_margin >= 0.0

    @property
    def energy_gain(self) -> float:
        return float(self.ledger.max() - self.ledger[0])

    @property
    def residual(self) -> np.ndarray:
        """H(t) - H(0) + dissipated(t) (J): the energy that came from neither the initial
        state nor the environment; <= 0 (to integration error) for a passive loop, growing
        for a loop fed by an unpaid moving goal."""
        return self.ledger - self.ledger[0] + self.dissipated

    def tracking_error(self, start: float = 0.0) -> np.ndarray:
        """|p(t) - p_target(t)| (m) for t >= start (s)."""
        sel = self.times >= start
        return np.linalg.norm(self.tool_position[sel] - self.target_position[sel], axis=1)

    def summary(self) -> dict:
        return {
            "rate_hz": self.rate, "timestep_s": self.timestep, "duration_s": self.duration,
            "H0_J": float(self.ledger[0]), "max_H_J": float(self.ledger.max()), "energy_gain_J": self.energy_gain,
            "error_estimate_J": self.error_estimate, "margin_J": self.margin, "refined_margin_J": self.refined_margin,
            "worst_margin_J": self.worst_margin, "ledger_holds": self.ledger_holds,
            "max_goal_speed_m_s": self.max_goal_speed, "min_tank_energy_J": self.min_tank_energy,
            "rms_tracking_error_m": float(np.sqrt(np.mean(self.tracking_error() ** 2))),
            "max_residual_J": float(self.residual.max()),
        }

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "TrackingRun":
        arrays = {"times", "tool_position", "goal_position", "target_position", "stiffness_scale", "tank_energy",
                  "ledger", "dissipated"}
        return cls(**{k: (np.asarray(d[k], dtype=np.float64) if k in arrays else d[k])
                      for k in cls.__dataclass_fields__})


def _apply_goal(controller, value) -> None:
    if value is None:
        return
    if isinstance(value, tuple) and len(value) == 2:
        controller.set_goal(value[0], value[1])
    else:
        controller.set_goal(value)


def _run(controller, env, scene, q0, qdot0, duration, period, timestep, goal, stiffness, every=1) -> dict:
    robot = controller.robot
    m = copy.copy(scene.mj_model)
    m.opt.timestep = timestep
    if int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    d.qvel[:] = qdot0
    substeps = int(round(period / timestep))
    nsteps = int(round(duration / timestep))
    site = scene.tool_site_id
    forces = env.force_elements
    N = nsteps + 1
    nq = robot.nq
    Q = np.zeros((N, nq)); P = np.zeros((N, 3)); R = np.zeros((N, 3, 3))
    GP = np.zeros((N, 3)); GR = np.zeros((N, 3, 3)); TP = np.zeros((N, 3))
    KS = np.zeros(N); T = np.zeros(N); KE = np.zeros(N); UPL = np.zeros(N); UENV = np.zeros(N)
    QD = np.zeros((N, nq)); V6 = np.zeros((N, 6)); VREF = np.zeros((N, 6)); PJ = np.zeros(N); PENV = np.zeros(N)
    joint_damping = m.dof_damping.copy()
    v_ref = np.zeros(6)
    jac = np.zeros((6, m.nv))
    Mv = np.zeros(m.nv)
    tau = np.zeros(nq)
    tank = controller.tank
    warn0 = d.warning[_BADQACC].number
    max_step = 0.0
    last_goal = controller.goal_position.copy()
    for k in range(N):
        mujoco.mj_step1(m, d)
        q, qdot = d.qpos.copy(), d.qvel.copy()
        if k % substeps == 0 and k < nsteps:
            t = k * timestep
            if goal is not None:
                _apply_goal(controller, goal(t))
            if stiffness is not None:
                kk = stiffness(t)
                if kk is not None:
                    controller.set_stiffness_scale(kk)
            tau = np.asarray(controller.update(q, qdot, period), dtype=np.float64)
            v_ref = controller._v_ref.copy() if controller.last_update.feedforward else np.zeros(6)
            if k:
                max_step = max(max_step, float(np.linalg.norm(controller.goal_position - last_goal)))
            last_goal = controller.goal_position.copy()
        p = d.site_xpos[site]
        mujoco.mj_jacSite(m, d, jac[:3], jac[3:], site)
        f_env = np.zeros(3)
        V6[k] = jac @ qdot
        v = V6[k, :3]
        for e in forces:
            f_env += e.force(p, v)
            UENV[k] += e.energy(p)
            PENV[k] += e.dissipation(p, v)
        QD[k], VREF[k] = qdot, v_ref
        PJ[k] = float(qdot @ (joint_damping * qdot))
        mujoco.mj_mulM(m, d, Mv, qdot)
        KE[k] = 0.5 * float(qdot @ Mv)
        UPL[k] = scene.payload_energy(d)
        Q[k], P[k], R[k] = q, p, d.site_xmat[site].reshape(3, 3)
        GP[k], GR[k], TP[k] = controller.goal_position, controller.goal_rotation, controller.target_position
        KS[k] = controller.stiffness_scale
        T[k] = 0.0 if tank is None else tank.energy
        if k == nsteps:
            break
        d.qfrc_applied[:] = tau + jac[:3].T @ f_env
        mujoco.mj_step2(m, d)
        if d.warning[_BADQACC].number != warn0 or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise NonFiniteOutputError(
                f"simulate_tracking: the state became non-finite at t = {(k + 1) * timestep:.6g} s; the loop diverged")
    E = R - GR
    V = (KS * (np.asarray(controller.policy.potential(P - GP), dtype=np.float64).reshape(N)
               + 0.25 * controller.rot_stiffness * np.einsum("nij,nij->n", E, E)) + controller.joint_potential(Q))
    H = V + KE + UPL + UENV + T
    # the controller's dampers: xdot . D(e_v) e_v + w . D_rot e_w + qdot . D_q qdot (e = velocity - reference)
    ev, ew = V6[:, :3] - VREF[:, :3], V6[:, 3:] - VREF[:, 3:]
    D = np.asarray(controller.policy.damping(ev), dtype=np.float64)
    PC = (np.einsum("ni,nij,nj->n", V6[:, :3], D, ev) + np.einsum("ni,ij,nj->n", V6[:, 3:], controller.rot_damping, ew)
          + np.sum(controller.joint_damping * QD * QD, axis=1))
    Pd = PC + PJ + PENV
    dissipated = np.zeros(N)
    dissipated[1:] = np.cumsum(0.5 * timestep * (Pd[1:] + Pd[:-1]))
    if not np.isfinite(H).all():
        raise NonFiniteOutputError("simulate_tracking: the energy ledger became non-finite")
    rows = slice(0, N, every)
    return {"times": (np.arange(N) * timestep)[rows], "tool_position": P[rows].copy(), "goal_position": GP[rows].copy(),
            "target_position": TP[rows].copy(), "stiffness_scale": KS[rows].copy(), "tank_energy": T[rows].copy(),
            "ledger": H[rows].copy(), "dissipated": dissipated[rows], "max_goal_speed": max_step / period}


def simulate_tracking(
    controller,
    q0,
    goal: Callable[[float], object] | None = None,
    *,
    stiffness: Callable[[float], float | None] | None = None,
    qdot0=None,
    duration: float = 2.0,
    rate: float = 1000.0,
    timestep: float | None = None,
    environment=(),
    payload=None,
    error_estimate: str | None = "halving",
) -> TrackingRun:
    """Closed loop with ``controller.update`` at ``rate`` Hz (see the module docstring).

    Args:
        controller: a CartesianESController (with or without a tank).
        q0, qdot0: initial joints (rad) and velocities (rad/s, default 0).
        goal: t (s) -> target position (3,), (position, rotation) or None (keep), fed to
            ``set_goal`` at every control sample; None: no schedule.
        stiffness: t -> stiffness scale (or None: keep), fed to ``set_stiffness_scale``.
        duration (s), rate (Hz), timestep (s, divides 1 / rate; default as simulate()).
        environment, payload: as :func:`es_impedance.closedloop.simulate.simulate`.
        error_estimate: "halving" or None.
    """
    from ..control.controller import CartesianESController

    if not isinstance(controller, CartesianESController):
        raise InvalidInputError(f"controller: expected a CartesianESController, got {type(controller).__name__}")
    robot = controller.robot
    q0 = robot.check_q(q0, "q0")
    qdot0 = np.zeros(robot.nq) if qdot0 is None else robot.check_q(qdot0, "qdot0")
    for f, name in ((goal, "goal"), (stiffness, "stiffness")):
        if f is not None and not callable(f):
            raise InvalidInputError(f"{name}: expected a function of t (s) or None, got {type(f).__name__}")
    duration = positive_float(duration, "duration", unit="s")
    rate = positive_float(rate, "rate", unit="Hz")
    period = 1.0 / rate
    timestep = default_timestep(rate) if timestep is None else positive_float(timestep, "timestep", unit="s")
    ratio = period / timestep
    if abs(ratio - round(ratio)) > 1e-6 * ratio or round(ratio) < 1:
        raise InvalidInputError(f"timestep: expected a divisor of 1/rate = {period:.6g} s, got {timestep!r} s")
    if error_estimate not in ("halving", None):
        raise InvalidInputError(f"error_estimate: expected 'halving' or None, got {error_estimate!r}")
    env = as_environment(environment, payload)
    scene = build_scene(robot, env)
    start = controller._motion_state()
    try:
        run = _run(controller, env, scene, q0, qdot0, duration, period, timestep, goal, stiffness)
        end = controller._motion_state()
        err_t = np.zeros(len(run["ledger"]))
        refined = None
        if error_estimate == "halving":
            controller._restore_motion_state(start)
            fine = _run(controller, env, scene, q0, qdot0, duration, period, timestep / 2, goal, stiffness, every=2)
            H, Hf = run["ledger"], fine["ledger"]
            n = min(len(H), len(Hf))
            err_t[:n] = 2.0 * np.maximum.accumulate(np.abs(H[:n] - Hf[:n]))
            err_t[n:] = err_t[n - 1]
            refined = float(np.min(Hf[0] + err_t[:len(Hf)] - Hf))
            controller._restore_motion_state(end)
    except BaseException:
        controller._restore_motion_state(start)
        raise
    H = run["ledger"]
    margin = float(np.min(H[0] + err_t - H))
    return TrackingRun(
        times=run["times"], tool_position=run["tool_position"], goal_position=run["goal_position"],
        target_position=run["target_position"], stiffness_scale=run["stiffness_scale"],
        tank_energy=run["tank_energy"], ledger=H, dissipated=run["dissipated"], error_estimate=float(err_t[-1]), margin=margin,
        refined_margin=refined, max_goal_speed=run["max_goal_speed"],
        min_tank_energy=float(run["tank_energy"].min()), rate=rate, timestep=timestep, duration=duration,
    )


def natural_frequency(controller, direction=None) -> float:
    """Undamped natural frequency (Hz) of the translational closed loop at its goal
    configuration along ``direction`` (default: the stiffest): sqrt(e^T K e / e^T Lambda e)
    / 2 pi, K = k Hess V_d(0) (N/m), Lambda the translational Cartesian inertia at q_home."""
    robot = controller.robot
    q = robot.q_home
    J = robot.jacobian(q)[:3]
    Lam = np.linalg.inv(J @ np.linalg.solve(robot.mass_matrix(q), J.T))
    K = controller.stiffness_scale * np.asarray(controller.policy.potential_hessian(np.zeros(3)), dtype=np.float64)
    if direction is None:
        w, V = np.linalg.eigh(K)
        e = V[:, -1]
    else:
        e = np.asarray(direction, dtype=np.float64)
        e = e / np.linalg.norm(e)
    return float(math.sqrt(float(e @ K @ e) / float(e @ Lam @ e)) / (2.0 * math.pi))
