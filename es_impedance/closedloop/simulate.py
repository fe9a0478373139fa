"""Closed-loop MuJoCo simulation of an arm controller with an energy ledger.

The physics runs with gravity ON at ``timestep``; the controller is sampled at ``rate`` Hz
and its torque held constant (zero-order hold) over the physics substeps of one control
period. Default timestep: the largest divisor of the control period that is <= 0.5 ms,
i.e. T / ceil(T / 0.5 ms) (0.5 ms at 1 kHz and at 250 Hz). The controller torque and the
environment's tool forces (J_p^T f, evaluated at every substep) enter through
``qfrc_applied``; rigid obstacles and joint limits act through MuJoCo's constraints.

Energy ledger (J). With V_ctrl the controller's potential (V_d + V_rot [+ posture, limits]),
KE = 1/2 qdot^T M_true qdot from MuJoCo's mass matrix (payload included), U_payload the
payload's gravitational potential (the controller's gravity compensation does not know the
payload) and U_env the energy stored in the environment's springs and walls:

    H(t) = V_ctrl(q) + KE + U_payload + U_env

Along an exact trajectory of the sampled-data loop (nominal gravity exactly cancelled),

    dH/dt = -P_ctrl - P_joint - P_env + qdot^T f_constraint + qdot^T (tau_held - tau(q, qdot))

with P_ctrl = xdot^T D xdot + w^T D_rot w + qdot^T D_q qdot (controller damping), P_joint =
qdot^T D_joint qdot (MuJoCo's joint damping), P_env >= 0 the environment's dampers, f_constraint
MuJoCo's constraint forces (rigid obstacles, joint limits) and tau_held - tau(q, qdot) the
zero-order-hold error of the sampled controller. Cumulative integrals (trapezoid over the
physics steps; the constraint work as f_c . (q_{k+1} - q_k)):

    dissipated(t)       of P_ctrl + P_joint + P_env
    constraint_work(t)  <= 0 for passive contacts started out of contact
    sampling_work(t)    energy injected (> 0) or removed by the zero-order hold

Reported:

    residual(t)    = H(t) - H(0) + dissipated(t)     (0 for the continuous law in free space;
                     > 0: energy from sampling, saturation, a non-passive term, the
                     constraints or the integrator)
    unaccounted(t) = residual(t) - constraint_work(t) - sampling_work(t): for a law of the
                     documented form the integrator's (and the quadrature's) error, otherwise
                     also the work of whatever term is not passive with respect to V_ctrl

Integrator error (law-independent): the run is repeated at half the physics timestep (same
control rate) and, Richardson for a first-order integrator,

    err(t)         = 2 max_{s <= t} |H_dt(s) - H_dt/2(s)|      (error_estimate = err(T))
    margin         = min_t [H(0) + err(t) - H(t)]              (>= 0: the ledger holds)
    global_margin  = H(0) + err(T) - max_t H(t)                (>= margin; for reference)

err(t) only uses the divergence of the two runs up to t, so an unstable or chaotic run,
whose two copies drift apart later, cannot hide an early energy gain behind a large final
error. ``refined_margin`` is the same margin of the half-step run (with err(t)); ``ledger_holds``
needs both. ``error_estimate=None`` skips the rerun (err = 0).

A non-finite torque or state (or MuJoCo's bad-acceleration warning) stops the run with
:class:`~es_impedance.exceptions.NonFiniteOutputError`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .._validation import positive_float
from .passive import ToolEnvironment, as_environment, build_scene
from ..exceptions import InvalidInputError, NonFiniteOutputError

__all__ = ["Trajectory", "simulate", "default_timestep", "MAX_DEFAULT_TIMESTEP"]

MAX_DEFAULT_TIMESTEP = 5e-4  # s

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
_INTEGRATOR_NAMES = {int(v): k for k, v in _INTEGRATORS.items()}
_INTEGRATOR_NAMES[int(mujoco.mjtIntegrator.mjINT_RK4)] = "rk4"
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass
class Trajectory:
    """One closed-loop run. Arrays have one row per physics step (N rows, t = 0 first).

    tau is the controller torque applied over the step that starts at that row (held
    between control samples). Energies in J, powers integrated to J, times in s.
    """

    times: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    tool_position: np.ndarray
    position_error: np.ndarray  # |p - p*| (m)
    orientation_error: np.ndarray  # angle of R R*^T (rad)
    storage: np.ndarray  # controller's own V(q, qdot) (nominal model, no payload)
    controller_potential: np.ndarray
    kinetic_energy: np.ndarray  # true, MuJoCo's M (payload included)
    payload_energy: np.ndarray
    environment_energy: np.ndarray
    dissipated: np.ndarray  # cumulative controller + joint + environment dissipation
    dissipated_controller: np.ndarray
    dissipated_joint: np.ndarray
    dissipated_environment: np.ndarray
    constraint_work: np.ndarray  # cumulative work of MuJoCo constraint forces on the robot
    ledger: np.ndarray  # H(t)
    residual: np.ndarray  # H(t) - H(0) + dissipated(t)
    sampling_work: np.ndarray  # cumulative work of tau_held - tau(q, qdot) (zero-order hold)
    unaccounted: np.ndarray  # residual - constraint_work - sampling_work
    error_estimate: float
    error_method: str
    margin: float  # min_t H(0) + err(t) - H(t) (J)
    global_margin: float  # H(0) + err(T) - max_t H(t) (J), >= margin
    rate: float
    timestep: float
    substeps: int
    integrator: str
    duration: float
    saturation_events: int  # control samples where the controller's own torque limit was active
    actuator_limit_exceedances: int  # control samples with tau outside the robot's actuator range
    contact_steps: int  # physics steps with an obstacle contact
    stopped_early: bool = False
    stop_reason: str = ""
    halving_difference: float | None = None  # max_t |H_dt - H_dt/2| (J)
    refined_margin: float | None = None  # margin of the half-timestep run (J)
    environment: list = field(default_factory=list)

    @property
    def identity_residual(self) -> np.ndarray:
        """residual - constraint_work (= sampling_work + unaccounted)."""
        return self.residual - self.constraint_work

    @property
    def worst_margin(self) -> float:
        """min(margin, refined_margin) (J)."""
        return float(self.margin if self.refined_margin is None else min(self.margin, self.refined_margin))

    @property
    def ledger_holds(self) -> bool:
        return bool(self.worst_margin >= 0.0)

    @property
    def energy_gain(self) -> float:
        """max_t H(t) - H(0) (J)."""
        return float(self.ledger.max() - self.ledger[0])

    def summary(self) -> dict:
        """Scalars of the run (JSON-friendly)."""
        return {
            "rate_hz": self.rate,
            "timestep_s": self.timestep,
            "substeps": self.substeps,
            "integrator": self.integrator,
            "duration_s": float(self.times[-1]),
            "H0_J": float(self.ledger[0]),
            "max_H_J": float(self.ledger.max()),
            "energy_gain_J": self.energy_gain,
            "margin_J": float(self.margin),
            "global_margin_J": float(self.global_margin),
            "error_estimate_J": float(self.error_estimate),
            "error_method": self.error_method,
            "halving_difference_J": self.halving_difference,
            "refined_margin_J": self.refined_margin,
            "worst_margin_J": self.worst_margin,
            "max_sampling_work_J": float(self.sampling_work.max()),
            "max_abs_unaccounted_J": float(np.abs(self.unaccounted).max()),
            "max_residual_J": float(self.residual.max()),
            "max_abs_identity_residual_J": float(np.abs(self.identity_residual).max()),
            "dissipated_J": float(self.dissipated[-1]),
            "constraint_work_J": float(self.constraint_work[-1]),
            "final_position_error_m": float(self.position_error[-1]),
            "final_orientation_error_rad": float(self.orientation_error[-1]),
            "saturation_events": self.saturation_events,
            "actuator_limit_exceedances": self.actuator_limit_exceedances,
            "contact_steps": self.contact_steps,
            "stopped_early": self.stopped_early,
            "stop_reason": self.stop_reason,
            "ledger_holds": self.ledger_holds,
        }


def default_timestep(rate: float) -> float:
    """T / ceil(T / 0.5 ms) with T = 1 / rate: the largest divisor of the control period
    not above 0.5 ms (s)."""
    period = 1.0 / rate
    return period / math.ceil(period / MAX_DEFAULT_TIMESTEP - 1e-9)


def simulate(
    controller,
    q0,
    qdot0=None,
    duration: float = 2.0,
    rate: float = 1000.0,
    timestep: float | None = None,
    environment=(),
    payload=None,
    *,
    integrator: str | None = None,
    error_estimate: str | None = "halving",
    stop_on_energy_gain: float | None = None,
) -> Trajectory:
    """Run ``controller`` on its robot in MuJoCo (gravity on) and keep the energy ledger.

    Args:
        controller: object with ``robot`` (a RobotModel), ``torque(q, qdot)``,
            ``potential_energy(q)``, ``dissipation(q, qdot)`` (and optionally
            ``storage``, ``goal_position``, ``goal_rotation``, ``torque_limits``), e.g. a
            :class:`~es_impedance.control.controller.CartesianESController`.
        q0, qdot0: initial joint positions (rad) and velocities (rad/s; default 0).
        duration: simulated time (s). rate: controller sample rate (Hz).
        timestep: physics step (s), must divide 1 / rate; default :func:`default_timestep`.
        environment: a ToolEnvironment or a sequence of ToolSpring / Wall / Obstacle.
        payload: a Payload (replaces the environment's own).
        integrator: None (the model's), "euler", "implicit" or "implicitfast".
        error_estimate: "halving" (rerun at timestep / 2, see the module docstring; triples
            the cost) or None (err = 0).
        stop_on_energy_gain: stop (without error) once H(t) - H(0) exceeds this (J);
            useful when scanning for unstable sample rates.

    Returns:
        :class:`Trajectory`. Raises InvalidInputError for bad arguments and
        NonFiniteOutputError when the torque or the state stops being finite.
    """
    robot = getattr(controller, "robot", None)
    for attr in ("torque", "potential_energy", "dissipation"):
        if not callable(getattr(controller, attr, None)):
            raise InvalidInputError(f"controller: expected an arm controller with a {attr}() method, got {type(controller).__name__}")
    if robot is None or not hasattr(robot, "mj_model"):
        raise InvalidInputError(f"controller: expected a controller with a .robot RobotModel, got {type(controller).__name__}")
    q0 = robot.check_q(q0, "q0")
    qdot0 = np.zeros(robot.nq) if qdot0 is None else robot.check_q(qdot0, "qdot0")
    duration = positive_float(duration, "duration", unit="s")
    rate = positive_float(rate, "rate", unit="Hz")
    period = 1.0 / rate
    if timestep is None:
        timestep = default_timestep(rate)
    else:
        timestep = positive_float(timestep, "timestep", unit="s")
        ratio = period / timestep
        if abs(ratio - round(ratio)) > 1e-6 * ratio or round(ratio) < 1:
            raise InvalidInputError(
                f"timestep: expected a divisor of the control period 1/rate = {period:.6g} s, got {timestep!r} s "
                f"(period / timestep = {ratio:.6g})"
            )
    if integrator is not None and integrator not in _INTEGRATORS:
        raise InvalidInputError(f"integrator: expected None or one of {sorted(_INTEGRATORS)}, got {integrator!r}")
    if error_estimate not in ("halving", None):
        raise InvalidInputError(f"error_estimate: expected 'halving' or None, got {error_estimate!r}")
    if stop_on_energy_gain is not None:
        stop_on_energy_gain = positive_float(stop_on_energy_gain, "stop_on_energy_gain", unit="J")
    env = as_environment(environment, payload)

    run = _run(controller, robot, env, q0, qdot0, duration, period, timestep, integrator, stop_on_energy_gain)
    H = run["ledger"]
    err_t = np.zeros(len(H))
    diff = refined = None
    if error_estimate == "halving":
        fine = _run(controller, robot, env, q0, qdot0, duration, period, timestep / 2, integrator,
                    stop_on_energy_gain, record_every=2, with_storage=False)
        Hf = fine["ledger"]
        n = min(len(H), len(Hf))
        err_t[:n] = 2.0 * np.maximum.accumulate(np.abs(H[:n] - Hf[:n]))
        err_t[n:] = err_t[n - 1]
        diff = float(np.abs(H[:n] - Hf[:n]).max())
        err_f = np.concatenate([err_t[:n], np.full(len(Hf) - n, err_t[n - 1])])
        refined = float(np.min(Hf[0] + err_f - Hf))
    err = float(err_t[-1])
    margin = float(np.min(H[0] + err_t - H))
    return Trajectory(
        error_estimate=err, error_method=error_estimate or "none", margin=margin,
        global_margin=float(H[0] + err - H.max()), rate=rate, timestep=timestep,
        duration=duration, halving_difference=diff, refined_margin=refined, environment=env.describe(), **run,
    )


def _controller_energy(controller, q, qdot, P, R, V6):
    """Controller potential V_ctrl (n,) and dissipated power P_ctrl (n,) at n states.

    For a CartesianESController whose potential_energy / dissipation are not overridden,
    its batched pieces (rotational_potential, joint_potential, dissipation_at) are used with
    one policy call for all rows
    (rotational_potential is still called per row when a subclass overrides it);
    otherwise the controller's own methods are called row by row.
    """
    from ..control.controller import CartesianESController

    n = q.shape[0]
    cls = type(controller)
    is_cart = isinstance(controller, CartesianESController)
    if is_cart and cls.potential_energy is CartesianESController.potential_energy:
        V = controller.stiffness_scale * np.asarray(controller.policy.potential(P - controller.goal_position),
                                                    dtype=np.float64).reshape(n)
        if cls.rotational_potential is CartesianESController.rotational_potential:
            V = V + controller.rotational_potential(R)
        else:
            V = V + np.array([float(controller.rotational_potential(R[i])) for i in range(n)])
        V = V + controller.joint_potential(q)
    else:
        V = np.array([float(controller.potential_energy(q[i])) for i in range(n)])
    if is_cart and cls.dissipation is CartesianESController.dissipation:
        Pc = np.asarray(controller.dissipation_at(qdot, V6), dtype=np.float64)
    else:
        Pc = np.array([float(controller.dissipation(q[i], qdot[i])) for i in range(n)])
    if not (np.isfinite(V).all() and np.isfinite(Pc).all()):
        raise NonFiniteOutputError("simulate: the controller's potential or dissipation became non-finite")
    return V, Pc


_CHUNK = 200  # physics steps per batched energy evaluation


def _run(controller, robot, env: ToolEnvironment, q0, qdot0, duration, period, timestep, integrator,
         stop_gain, record_every: int = 1, with_storage: bool = True) -> dict:
    scene = build_scene(robot, env)
    m = copy.copy(scene.mj_model)
    m.opt.timestep = timestep
    if integrator is not None:
        m.opt.integrator = _INTEGRATORS[integrator]
    if int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
        raise InvalidInputError(
            "integrator: the model uses RK4, which mj_step1/mj_step2 do not support; pass integrator='implicitfast'"
        )
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    d.qvel[:] = qdot0
    nq = robot.nq
    substeps = int(round(period / timestep))
    nsteps = int(round(duration / timestep))
    site = scene.tool_site_id
    forces = env.force_elements
    damping = m.dof_damping.copy()
    limits = getattr(controller, "torque_limits", None)
    act_lo, act_hi = np.asarray(robot.torque_lower), np.asarray(robot.torque_upper)

    N = nsteps + 1
    Q = np.zeros((N, nq)); QD = np.zeros((N, nq)); TAU = np.zeros((N, nq))
    P = np.zeros((N, 3)); R = np.zeros((N, 3, 3)); V6 = np.zeros((N, 6))
    KE = np.zeros(N); UPL = np.zeros(N); UENV = np.zeros(N); PENV = np.zeros(N); PJ = np.zeros(N)
    WC = np.zeros(N); VC = np.zeros(N); PC = np.zeros(N)
    TC = np.zeros((N, nq))  # tau(q_k, qdot_k), the law evaluated at every physics step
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
        else:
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
        if scene.obstacle_geom_ids and scene.robot_contacts(d):
            contact_steps += 1
        if (k + 1 - done >= _CHUNK or k == nsteps) and (stop_gain is not None or k == nsteps):
            VC[done:k + 1], PC[done:k + 1] = _controller_energy(
                controller, Q[done:k + 1], QD[done:k + 1], P[done:k + 1], R[done:k + 1], V6[done:k + 1])
            if stop_gain is not None:
                H = VC[done:k + 1] + KE[done:k + 1] + UPL[done:k + 1] + UENV[done:k + 1]
                H0 = VC[0] + KE[0] + UPL[0] + UENV[0]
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
    # zero-order-hold work over step k (torque TAU[k] held): trapezoid of qdot . (TAU[k] - tau(q, qdot))
    held = TAU[:end - 1]
    left = np.einsum("ni,ni->n", QD[:end - 1], held - TC[:end - 1])
    right = np.einsum("ni,ni->n", QD[1:end], held - TC[1:end])
    cum[3, 1:] = np.cumsum(0.5 * timestep * (left + right))
    H = VC[sl] + KE[sl] + UPL[sl] + UENV[sl]
    rows = slice(0, end, record_every)
    goal_p = getattr(controller, "goal_position", None)
    goal_R = getattr(controller, "goal_rotation", None)
    Pr, Rr = P[rows], R[rows]
    pos_err = np.linalg.norm(Pr - goal_p, axis=1) if goal_p is not None else np.zeros(len(Pr))
    if goal_R is not None:
        c = np.clip(0.5 * (np.einsum("nij,ij->n", Rr, goal_R) - 1.0), -1.0, 1.0)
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
    out = {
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
        "integrator": _INTEGRATOR_NAMES.get(int(m.opt.integrator), str(m.opt.integrator)),
        "saturation_events": saturation, "actuator_limit_exceedances": exceed, "contact_steps": contact_steps,
        "stopped_early": stopped, "stop_reason": reason,
    }
    return out
