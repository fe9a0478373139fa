"""Shared pieces of the controller checks: tolerances, result helpers, probing copies of a
controller and the exact power balance on the Pinocchio model (see verify.controller for
what each check tests)."""

from __future__ import annotations

import copy
import math
import time

import numpy as np
import pinocchio as pin

from es_impedance.control.controller import CartesianESController
from es_impedance.control.law import rotation_error
from es_impedance.control.terms import limit_excess
from es_impedance.exceptions import InvalidInputError

from .results import CheckResult, exception_cause
from .search import search_settings  # the one hypothesis configuration of every verify search

__all__ = ["TOLERANCES", "BIG", "ControllerCheckResult", "positive_float", "check_result", "error_result", "robot_of",
           "probe_copy", "count_arg", "random_q", "power_balance", "axis_angle", "search_settings"]

#: Tolerances (relative unless a unit is given).
TOLERANCES = {
    "power": 1e-8,  # pointwise: dV/dt <= supply + tol * scale
    "power_fd": 1e-6,  # same, where dV/dt of a potential comes from central differences
    "skew": 1e-6,  # |Mdot_fd - (C + C^T)| and |N + N^T| relative to |M| |qdot| (+ fd noise)
    "rotation_lipschitz": 10.0,  # allowed |dtau| / (k_rot ||J_w|| 2 delta)
    "gravity": 1e-6,  # |tau(q, 0) - g(q)| <= tol (|g| + 1 N m)
    "null_damping": 1e-9,  # N m s/rad: min power / |qdot|^2 in the null space
}


# ============================================================================ results
BIG = float(np.finfo(np.float64).max)

#: the one result type (kept under its old name for callers)
ControllerCheckResult = CheckResult


def positive_float(value, name: str, unit: str = "") -> float:
    """A finite float > 0, else InvalidInputError naming ``name``."""
    u = f" ({unit})" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"{name}: expected a finite number > 0{u}, got {value!r}")
    f = float(value)
    if not (math.isfinite(f) and f > 0):
        raise InvalidInputError(f"{name}: expected a finite number > 0{u}, got {value!r}")
    return f


def check_result(name, passed, margin, meaning, message, t0, counterexample=None, **details) -> CheckResult:
    """The CheckResult of a controller check named ``name`` started at ``t0``
    (time.perf_counter()); ``details`` keep the numbers (``tolerance``, ``samples``: the
    result's tolerance and evaluation count)."""
    tol = details.get("tolerance", 0.0)
    return CheckResult(name=name, passed=passed, margin=margin, tolerance=tol if isinstance(tol, (int, float)) else 0.0,
                       margin_meaning=meaning, counterexample=counterexample,
                       evaluations=int(details.get("samples", 0) or 0) if isinstance(details.get("samples", 0), (int, np.integer)) else 0,
                       seconds=time.perf_counter() - t0, message=message, details=details)


def error_result(name: str, exc: Exception, t0: float, meaning: str = "") -> CheckResult:
    """A failed CheckResult for a check whose controller (or own code) raised ``exc``:
    message "ERROR: ... raised <one-line cause>", ``details["error"]`` the cause (a check
    that raised never passes, diagnostics included)."""
    cause = exception_cause(exc)
    return check_result(name, False, -BIG, meaning, f"ERROR: the check raised {cause}", t0, error=cause)


def robot_of(controller):
    """The RobotModel a controller runs on."""
    return controller.robot


def _overridden(controller, name: str) -> bool:
    return getattr(type(controller), name) is not getattr(CartesianESController, name)


def probe_copy(controller, goal_p=None, goal_R=None, strip=False):
    """Shallow copy of the controller (the original is never changed), optionally with
    another goal and without optional terms."""
    c = copy.copy(controller)
    if strip:
        c.posture = None
        c.joint_limits = None
        c.torque_limits = None
    if goal_p is not None:
        c.goal_position = np.array(goal_p, dtype=np.float64)
    if goal_R is not None:
        c.goal_rotation = np.array(goal_R, dtype=np.float64)
    return c


def count_arg(value, name: str, minimum: int = 1) -> int:
    """An integer >= ``minimum`` (not a bool), else InvalidInputError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def random_q(rng: np.random.Generator, robot, shrink: float = 0.02) -> np.ndarray:
    """Joint positions drawn uniformly inside the limits, ``shrink`` of each range off each end."""
    span = robot.upper - robot.lower
    return rng.uniform(robot.lower + shrink * span, robot.upper - shrink * span)


def _potential_rate_fd(controller, q: np.ndarray, qdot: np.ndarray, step: float = 1e-4) -> float:
    """d/dt potential_energy(q(t)) along qdot by 4th-order central differences."""
    n = float(np.linalg.norm(qdot))
    if n == 0.0:
        return 0.0
    u = qdot / n
    V = [float(controller.potential_energy(q + s * step * u)) for s in (-2, -1, 1, 2)]
    return n * (V[0] - 8 * V[1] + 8 * V[2] - V[3]) / (12 * step)


def power_balance(controller, q, qdot, tau_ext) -> dict:
    """Exact storage rate of the closed loop on the controller's Pinocchio model.

    Returns a dict (W): dVdt, supply = qdot^T tau_ext, dissipation
    (xdot^T D xdot + w^T D_rot w + qdot^T D_q qdot), predicted = supply - dissipation,
    scale (sum of magnitudes of the terms), kinetic (d/dt 1/2 qdot^T M qdot), potential
    (d/dt of the controller potential), potential_fd (central differences of
    potential_energy), method ("analytic" | "finite_difference"), saturated (bool).
    """
    robot = robot_of(controller)
    q = robot.check_q(q, "q")
    qdot = robot.check_q(qdot, "qdot")
    tau_ext = robot.check_q(tau_ext, "tau_ext")
    m, d = robot.pin_model, robot.pin_model.createData()
    tau = np.asarray(controller.torque(q, qdot), dtype=np.float64)
    qdd = pin.aba(m, d, q, qdot, tau + tau_ext).copy()
    M = robot.mass_matrix(q)
    C = robot.coriolis_matrix(q, qdot)
    Mqdd = float(qdot @ M @ qdd)
    half_Mdot = 0.5 * float(qdot @ (C + C.T) @ qdot)
    kinetic = Mqdd + half_Mdot
    J = robot.jacobian(q)
    p, R = robot.forward_kinematics(q)
    xdot, w = J[:3] @ qdot, J[3:] @ qdot
    pot_terms = []
    analytic_ok = not (_overridden(controller, "potential_energy") or _overridden(controller, "rotational_potential"))
    fd = _potential_rate_fd(controller, q, qdot)
    if analytic_ok:
        ks = getattr(controller, "stiffness_scale", 1.0)  # the tank's stiffness scale (es_impedance.control.goal_motion)
        g = controller.policy.potential_grad(p - controller.goal_position)
        pot_terms.append(ks * float(g @ xdot))
        pot_terms.append(ks * controller.rot_stiffness * float(w @ rotation_error(R, controller.goal_rotation)))
        post = controller.posture
        if post is not None and not post.projected:
            pot_terms.append(float((post.stiffness * (q - post.q_ref)) @ qdot))
        lim = controller.joint_limits
        if lim is not None:
            below, above = limit_excess(q, robot.lower, robot.upper, lim.margin)
            pot_terms.append(float((lim.stiffness * (above - below)) @ qdot))
        potential = float(sum(pot_terms))
        method = "analytic"
    else:
        potential = fd
        pot_terms.append(fd)
        method = "finite_difference"
    D = controller.policy.damping(xdot)
    diss = float(xdot @ D @ xdot + w @ controller.rot_damping @ w + qdot @ (controller.joint_damping * qdot))
    supply = float(qdot @ tau_ext)
    dVdt = potential + kinetic
    V_scale = abs(float(controller.potential_energy(q))) * float(np.linalg.norm(qdot))
    scale = (abs(Mqdd) + abs(half_Mdot) + sum(abs(t) for t in pot_terms) + abs(supply) + diss
             + float(np.abs(qdot) @ np.abs(tau)) + 1e-300)
    limits = getattr(controller, "torque_limits", None)
    saturated = bool(limits is not None and np.any((tau <= limits[0]) | (tau >= limits[1])))
    return {
        "dVdt": dVdt, "supply": supply, "dissipation": diss, "predicted": supply - diss, "scale": scale,
        "fd_noise": 1e-12 * V_scale / 1e-4 + 1e-10 * scale, "kinetic": kinetic, "potential": potential,
        "potential_fd": fd, "method": method, "saturated": saturated, "tau": tau,
    }




def axis_angle(n: np.ndarray, theta: float) -> np.ndarray:
    """Rotation matrix of angle theta (rad) about the unit axis n (Rodrigues)."""
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
