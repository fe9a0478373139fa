"""Closed-loop MuJoCo runs of a controller whose goal and stiffness move, with the tank ledger.

:func:`simulate_tracking` runs a :class:`~es_impedance.control.controller.CartesianESController` on its
robot in MuJoCo (gravity on), through the one closed loop
:func:`es_impedance.closedloop.simulate.simulate` with ``step="update"``. At every control sample t_k = k / rate it feeds the schedules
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

The controller's state (goal, target, scale, tank) is restored before each run, so the
two runs and the caller see the same start.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable

import mujoco
import numpy as np

from ..exceptions import InvalidInputError
from .simulate import simulate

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
    """Closed loop with ``controller.update`` at ``rate`` Hz (see the module docstring):
    :func:`~es_impedance.closedloop.simulate.simulate` with ``step="update"`` (a model that
    integrates with RK4 runs with "implicitfast": the loop needs mj_step1/mj_step2).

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
    rk4 = int(controller.robot.mj_model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4)
    tr = simulate(controller, q0, qdot0, duration, rate, timestep, environment, payload,
                  integrator="implicitfast" if rk4 else None, error_estimate=error_estimate, goal=goal,
                  stiffness=stiffness, step="update")
    return TrackingRun(
        times=tr.times, tool_position=tr.tool_position, goal_position=tr.goal_position,
        target_position=tr.target_position, stiffness_scale=tr.stiffness_scale, tank_energy=tr.tank_energy,
        ledger=tr.ledger, dissipated=tr.dissipated, error_estimate=tr.error_estimate, margin=tr.margin,
        refined_margin=tr.refined_margin, max_goal_speed=tr.max_goal_speed,
        min_tank_energy=float(tr.tank_energy.min()), rate=tr.rate, timestep=tr.timestep, duration=tr.duration,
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
