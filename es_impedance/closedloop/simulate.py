"""Closed-loop MuJoCo simulation of an arm controller with an energy ledger: ONE loop for
fixed goals (``controller.torque`` at the samples) and for goals and stiffness that move
(``controller.update``, optional schedules ``goal(t)`` and ``stiffness(t)``; the tank's
ledger, :func:`es_impedance.closedloop.tracking.simulate_tracking` is its wrapper).

The physics runs with gravity ON at ``timestep``; the controller is sampled at ``rate`` Hz
and its torque held constant (zero-order hold) over the physics substeps of one control
period (the loop itself: :class:`es_impedance.closedloop.loop.LedgerLoop`). Default timestep: the largest divisor of the control period that is <= 0.5 ms,
i.e. T / ceil(T / 0.5 ms) (0.5 ms at 1 kHz and at 250 Hz). The controller torque and the
environment's tool forces (J_p^T f, evaluated at every substep) enter through
``qfrc_applied``; rigid obstacles and joint limits act through MuJoCo's constraints.

Energy ledger (J). With V_ctrl the controller's potential (V_d + V_rot [+ posture, limits]),
KE = 1/2 qdot^T M_true qdot from MuJoCo's mass matrix (payload included), U_payload the
payload's gravitational potential (the controller's gravity compensation does not know the
payload) and U_env the energy stored in the environment's springs and walls:

    H(t) = V_ctrl(q) + KE + U_payload + U_env [+ T(t)]

(moving goals: V_ctrl relative to the goal and stiffness scale of the current control
period, k V_d(p - p*(t)) + V_rot(R; R*(t), k k_rot) [+ V_joint], plus the tank level T).

Along an exact trajectory of the sampled-data loop (nominal gravity exactly cancelled),

    dH/dt = -P_ctrl - P_joint - P_env + qdot^T f_constraint + qdot^T (tau_held - tau(q, qdot))

with P_ctrl = xdot^T D xdot + w^T D_rot w + qdot^T D_q qdot (controller damping), P_joint =
qdot^T D_joint qdot (MuJoCo's joint damping), P_env >= 0 the environment's dampers, f_constraint
MuJoCo's constraint forces (rigid obstacles, joint limits) and tau_held - tau(q, qdot) the
zero-order-hold error of the sampled controller. Cumulative integrals (trapezoid over the
physics steps; the constraint work as f_c . (q_{k+1} - q_k)):

    dissipated(t)       of P_ctrl + P_joint + P_env
    constraint_work(t)  <= 0 for passive contacts started out of contact
    sampling_work(t)    energy injected (> 0) or removed by the zero-order hold (fixed
                        goals: the law is evaluated at every physics step for it; with
                        ``update`` it is not, and reported as 0)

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

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .._validation import positive_float
from .loop import INTEGRATORS, LedgerLoop
from .passive import as_environment, build_scene
from ..exceptions import InvalidInputError

__all__ = ["Trajectory", "simulate", "default_timestep", "MAX_DEFAULT_TIMESTEP", "STEPS"]

MAX_DEFAULT_TIMESTEP = 5e-4  # s

#: how the controller is stepped at the control samples: "torque" (fixed goal) or "update"
STEPS = ("torque", "update")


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
    step: str = "torque"  # "torque" (fixed goal) or "update" (moving goal, stiffness, tank)
    goal_position: np.ndarray | None = None  # (N, 3) the goal the law used (m); None: no goal attribute
    target_position: np.ndarray | None = None  # (N, 3) the target the goal moved to (m)
    stiffness_scale: np.ndarray | None = None  # (N,)
    tank_energy: np.ndarray | None = None  # (N,) J, "update" runs (0 without a tank); None for "torque" runs
    max_goal_speed: float = 0.0  # largest goal displacement per control period / period (m/s)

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
    goal: Callable[[float], object] | None = None,
    stiffness: Callable[[float], float | None] | None = None,
    step: str | None = None,
) -> Trajectory:
    """Run ``controller`` on its robot in MuJoCo (gravity on) and keep the energy ledger.

    Args:
        controller: object with ``robot`` (a RobotModel), ``torque(q, qdot)``,
            ``potential_energy(q)``, ``dissipation(q, qdot)`` (and optionally
            ``storage``, ``goal_position``, ``goal_rotation``, ``torque_limits``), e.g. a
            :class:`~es_impedance.control.controller.CartesianESController` (required for
            ``step="update"``).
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
        goal: t (s) -> target position (3,), (position, rotation) or None (keep), fed to
            ``set_goal`` at every control sample; None: no schedule.
        stiffness: t -> stiffness scale (or None: keep), fed to ``set_stiffness_scale``.
        step: "torque" (``controller.torque``, the goal fixed) or "update"
            (``controller.update(q, qdot, 1 / rate)``: goal, stiffness and tank move; the
            tank is in the ledger); default "update" with a schedule, else "torque". An
            "update" run restores the controller's state (goal, target, scale, tank) to its
            start before the half-step rerun and to the end of the first run after it.

    Returns:
        :class:`Trajectory`. Raises InvalidInputError for bad arguments and
        NonFiniteOutputError when the torque or the state stops being finite.
    """
    robot = getattr(controller, "robot", None)
    if step is None:
        step = "update" if (goal is not None or stiffness is not None) else "torque"
    if step not in STEPS:
        raise InvalidInputError(f"step: expected one of {STEPS} or None, got {step!r}")
    if step == "update":
        from ..control.controller import CartesianESController

        if not isinstance(controller, CartesianESController):
            raise InvalidInputError(f"controller: expected a CartesianESController, got {type(controller).__name__}")
    for attr in ("torque", "potential_energy", "dissipation"):
        if not callable(getattr(controller, attr, None)):
            raise InvalidInputError(f"controller: expected an arm controller with a {attr}() method, got {type(controller).__name__}")
    if robot is None or not hasattr(robot, "mj_model"):
        raise InvalidInputError(f"controller: expected a controller with a .robot RobotModel, got {type(controller).__name__}")
    q0 = robot.check_q(q0, "q0")
    qdot0 = np.zeros(robot.nq) if qdot0 is None else robot.check_q(qdot0, "qdot0")
    for f, name in ((goal, "goal"), (stiffness, "stiffness")):
        if f is not None and not callable(f):
            raise InvalidInputError(f"{name}: expected a function of t (s) or None, got {type(f).__name__}")
    if step == "torque" and (goal is not None or stiffness is not None):
        raise InvalidInputError("step: goal and stiffness schedules need step='update' (set_goal and "
                                "set_stiffness_scale act through update), got step='torque'")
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
    if integrator is not None and integrator not in INTEGRATORS:
        raise InvalidInputError(f"integrator: expected None or one of {sorted(INTEGRATORS)}, got {integrator!r}")
    if error_estimate not in ("halving", None):
        raise InvalidInputError(f"error_estimate: expected 'halving' or None, got {error_estimate!r}")
    if stop_on_energy_gain is not None:
        stop_on_energy_gain = positive_float(stop_on_energy_gain, "stop_on_energy_gain", unit="J")
    env = as_environment(environment, payload)
    scene = build_scene(robot, env)
    loop = LedgerLoop(controller, robot, env, scene, q0, qdot0, duration, period, integrator, stop_on_energy_gain, goal,
                 stiffness, step == "update")
    start = controller.snapshot() if loop.moving else None
    fine = None
    try:
        run = loop.run(timestep)
        if error_estimate == "halving":
            end = controller.snapshot() if loop.moving else None
            if loop.moving:
                controller.restore(start)
            fine = loop.run(timestep / 2, record_every=2, with_storage=False)
            if loop.moving:
                controller.restore(end)
    except BaseException:
        if loop.moving:
            controller.restore(start)
        raise
    H = run["ledger"]
    err_t = np.zeros(len(H))
    diff = refined = None
    if fine is not None:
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
        duration=duration, halving_difference=diff, refined_margin=refined, environment=env.describe(),
        step=step, **run,
    )
