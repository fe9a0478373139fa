"""Structural and pointwise controller checks on the Pinocchio model: pointwise passivity,
Mdot - 2C skew symmetry, rotation-law continuity, gravity compensation, null-space joint
damping, optional terms (see verify.controller)."""

from __future__ import annotations

import math
import time

import hypothesis
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from es_impedance.exceptions import ESImpedanceError

from .controller_base import (
    TOLERANCES,
    ControllerCheckResult,
    check_result,
    error_result,
    search_settings,
    robot_of,
    probe_copy,
    random_q,
    power_balance,
    axis_angle,
)


# ============================================================================ checks
def check_pointwise_passivity(controller, seed: int = 0, examples: int = 40, batch: int = 6) -> ControllerCheckResult:
    """dV/dt <= qdot^T tau_ext at random states (see the module docstring)."""
    t0 = time.perf_counter()
    name = "pointwise_passivity"
    meaning = "min over samples of (qdot^T tau_ext - dV/dt) / scale + tol (dimensionless)"
    robot = robot_of(controller)
    worst = {"margin": math.inf, "ce": None}
    worst_identity = [0.0]
    worst_fd = [0.0]
    stats = {"samples": 0, "saturated_samples": 0, "saturated_violations": 0, "violations": 0, "method": None}

    def evaluate(q, qdot, tau_ext):
        b = power_balance(controller, q, qdot, tau_ext)
        stats["samples"] += 1
        stats["method"] = b["method"]
        tol = TOLERANCES["power"] if b["method"] == "analytic" else TOLERANCES["power_fd"]
        slack = tol * b["scale"] + (b["fd_noise"] if b["method"] != "analytic" else 0.0)
        margin = (b["supply"] - b["dVdt"] + slack) / b["scale"]
        identity = abs(b["dVdt"] - b["predicted"]) / b["scale"]
        worst_identity[0] = max(worst_identity[0], identity)
        worst_fd[0] = max(worst_fd[0], abs(b["potential"] - b["potential_fd"]) / (b["scale"] + b["fd_noise"] * 1e10))
        if b["saturated"]:
            stats["saturated_samples"] += 1
            if margin < 0:
                stats["saturated_violations"] += 1
        elif margin < 0:
            stats["violations"] += 1
        if margin < worst["margin"] and not b["saturated"]:
            worst["margin"] = margin
            worst["ce"] = {"q": q, "qdot": qdot, "tau_ext": tau_ext, "dVdt_W": b["dVdt"], "supply_W": b["supply"],
                           "predicted_W": b["predicted"], "dissipation_W": b["dissipation"]}
        return margin

    @search_settings(examples)
    @hypothesis.seed(int(seed))
    @given(st.integers(0, 2**32 - 1), st.floats(-4.0, 0.5), st.floats(-3.0, 1.0), st.booleans())
    def search(s, log_v, log_t, zero_ext):
        rng = np.random.default_rng(s)
        m = math.inf
        for _ in range(batch):
            q = random_q(rng, robot)
            dirv = rng.standard_normal(robot.nq)
            qdot = 10.0**log_v * dirv / np.linalg.norm(dirv)
            tau_ext = np.zeros(robot.nq) if zero_ext else 10.0**log_t * rng.standard_normal(robot.nq)
            m = min(m, evaluate(q, qdot, tau_ext))
        hypothesis.target(float(np.clip(-m, -1e12, 1e12)), label="violation")

    try:
        # deterministic probes: rest, and pure self-motion / gravity directions
        rng = np.random.default_rng(seed)
        for _ in range(4):
            q = random_q(rng, robot)
            evaluate(q, np.zeros(robot.nq), np.zeros(robot.nq))
            g = robot.gravity(q)
            if np.linalg.norm(g) > 0:
                for sign in (1.0, -1.0):  # along and against gravity
                    evaluate(q, sign * 1e-3 * g / np.linalg.norm(g), np.zeros(robot.nq))
        search()
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    margin = worst["margin"] if math.isfinite(worst["margin"]) else 0.0
    passed = margin >= 0
    msg = ("OK: dV/dt <= qdot^T tau_ext at {} samples".format(stats["samples"]) if passed else
           "FAILED: dV/dt exceeds the supplied power qdot^T tau_ext ({} of {} samples): the closed loop is "
           "not passive with storage V".format(stats["violations"], stats["samples"]))
    return check_result(name, passed, margin, meaning, msg, t0, None if passed else worst["ce"],
                        worst_identity_deviation=worst_identity[0], potential_rate_fd_deviation=worst_fd[0],
                        tolerance=TOLERANCES["power"], **stats, worst_counterexample=worst["ce"])


def check_skew_symmetry(robot, seed: int = 0, samples: int = 30) -> ControllerCheckResult:
    """Mdot - 2C skew-symmetric and Mdot = C + C^T, Mdot from central differences of crba."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    worst, ce = math.inf, None
    worst_fd = 0.0
    h = 1e-4
    for _ in range(samples):
        q = random_q(rng, robot)
        v = rng.standard_normal(robot.nq) * 10.0 ** rng.uniform(-2, 0.5)
        n = float(np.linalg.norm(v))
        u = v / n
        Ms = [robot.mass_matrix(q + s * h * u) for s in (-2, -1, 1, 2)]
        Mdot_fd = n * (Ms[0] - 8 * Ms[1] + 8 * Ms[2] - Ms[3]) / (12 * h)
        C = robot.coriolis_matrix(q, v)
        N = Mdot_fd - 2 * C
        scale = float(np.linalg.norm(robot.mass_matrix(q), 2)) * n
        err_skew = float(np.abs(N + N.T).max()) / scale
        err_fd = float(np.abs(Mdot_fd - (C + C.T)).max()) / scale
        worst_fd = max(worst_fd, err_fd)
        m = TOLERANCES["skew"] - max(err_skew, err_fd)
        if m < worst:
            worst, ce = m, {"q": q, "qdot": v, "skew_defect": err_skew, "mdot_defect": err_fd}
    passed = worst >= 0
    return check_result("skew_symmetry", passed, worst / TOLERANCES["skew"],
                        "1 - max(|N + N^T|, |Mdot_fd - C - C^T|) / (tol |M| |qdot|), N = Mdot - 2C",
                        "OK: Mdot - 2C is skew-symmetric (Mdot by central differences of crba)" if passed else
                        "FAILED: Mdot - 2C is not skew-symmetric: the Coriolis matrix does not match the mass matrix",
                        t0, None if passed else ce, samples=samples, worst_mdot_deviation=worst_fd, tolerance=TOLERANCES["skew"])


def check_rotation_continuity(controller, seed: int = 0, samples: int = 12, delta: float = 1e-4) -> ControllerCheckResult:
    """Torque jump across theta = pi (see the module docstring)."""
    t0 = time.perf_counter()
    name = "rotation_continuity"
    meaning = "min over samples of 1 - |tau(pi - delta) - tau(pi + delta)| / (L k_rot ||J_w|| 2 delta)"
    robot = robot_of(controller)
    rng = np.random.default_rng(seed)
    k = float(controller.rot_stiffness)
    worst, ce = math.inf, None
    try:
        for i in range(samples):
            q = random_q(rng, robot, 0.1)
            p, R = robot.forward_kinematics(q)
            n = rng.standard_normal(3)
            n /= np.linalg.norm(n)
            Jw = robot.jacobian(q)[3:]
            taus = []
            for theta in (math.pi - delta, math.pi + delta):
                E = axis_angle(n, theta)  # desired R R*^T
                c = probe_copy(controller, p, E.T @ R, strip=True)
                taus.append(np.asarray(c.torque(q, np.zeros(robot.nq)), dtype=np.float64))
            jump = float(np.linalg.norm(taus[0] - taus[1]))
            allowed = TOLERANCES["rotation_lipschitz"] * k * float(np.linalg.norm(Jw, 2)) * 2 * delta
            m = 1.0 - jump / allowed
            if m < worst:
                worst, ce = m, {"q": q, "axis": n, "delta_rad": delta, "torque_jump_Nm": jump, "allowed_Nm": allowed,
                                "jump_over_k_rot": jump / k}
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    passed = worst >= 0
    return check_result(name, passed, worst, meaning,
                        "OK: the rotational torque is continuous across theta = pi" if passed else
                        "FAILED: the rotational torque jumps by {:.3g} N m across theta = pi (a sign-flip / hemisphere "
                        "discontinuity)".format(ce["torque_jump_Nm"]), t0, None if passed else ce,
                        samples=samples, delta_rad=delta, worst=ce)


def check_gravity_compensation(controller, seed: int = 0, samples: int = 10) -> ControllerCheckResult:
    """tau(q, 0) == g(q) with the goal at the tool (optional terms removed), and the fact."""
    t0 = time.perf_counter()
    name = "gravity_compensation"
    meaning = "min over samples of 1 - |tau(q, 0) - g(q)| / (tol (|g(q)| + 1 N m))"
    robot = robot_of(controller)
    rng = np.random.default_rng(seed)
    fact = bool(controller.passivity_facts().get("gravity_compensation", False))
    worst, ce = math.inf, None
    try:
        for _ in range(samples):
            q = random_q(rng, robot)
            p, R = robot.forward_kinematics(q)
            c = probe_copy(controller, p, R, strip=True)
            tau = np.asarray(c.torque(q, np.zeros(robot.nq)), dtype=np.float64)
            g = robot.gravity(q)
            err = float(np.linalg.norm(tau - g))
            m = 1.0 - err / (TOLERANCES["gravity"] * (float(np.linalg.norm(g)) + 1.0))
            if m < worst:
                worst, ce = m, {"q": q, "tau_at_rest_Nm": tau, "gravity_Nm": g, "error_Nm": err}
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    passed = fact and worst >= 0
    if passed:
        msg = "OK: tau(q, 0) at the goal equals the Pinocchio gravity torque"
    elif not fact:
        msg = "FAILED: gravity compensation is off (the arm sags; passivity of V needs g(q) cancelled)"
    else:
        msg = "FAILED: the torque at rest differs from g(q) by {:.3g} N m".format(ce["error_Nm"])
    return check_result(name, passed, worst if fact else min(worst, -1.0), meaning, msg, t0, None if passed else ce,
                        structural=fact, worst=ce)


def check_joint_damping(controller, seed: int = 0, samples: int = 10) -> ControllerCheckResult:
    """D_q > 0 and strictly positive dissipation of self-motion (qdot in null(J))."""
    t0 = time.perf_counter()
    name = "joint_damping"
    meaning = "min over null-space samples of -qdot^T (tau(q, qdot) - tau(q, 0)) / |qdot|^2 - 1e-9 (N m s/rad)"
    robot = robot_of(controller)
    rng = np.random.default_rng(seed)
    Dq = np.asarray(controller.joint_damping, dtype=np.float64)
    fact = bool(np.all(Dq > 0))
    worst, ce = math.inf, None
    try:
        for _ in range(samples):
            q = random_q(rng, robot)
            J = robot.jacobian(q)
            _, _, Vt = np.linalg.svd(J)
            null = Vt[-1]
            qdot = 0.1 * null
            tau_v = np.asarray(controller.torque(q, qdot), dtype=np.float64)
            tau_0 = np.asarray(controller.torque(q, np.zeros(robot.nq)), dtype=np.float64)
            power = -float(qdot @ (tau_v - tau_0))
            b = power / float(qdot @ qdot)
            m = b - TOLERANCES["null_damping"]
            if m < worst:
                worst, ce = m, {"q": q, "qdot_null": qdot, "dissipated_power_W": power, "damping_Nms_per_rad": b}
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    passed = fact and worst >= 0
    reasons = []
    if not fact:
        reasons.append(f"D_q has entries <= 0 ({Dq.tolist()} N m s/rad)")
    if worst < 0:
        reasons.append("null-space self-motion is not dissipated (effective damping {:.3g} N m s/rad)".format(
            ce["damping_Nms_per_rad"]))
    msg = "OK: D_q > 0 and self-motion is dissipated" if passed else "FAILED: " + "; ".join(reasons)
    return check_result(name, passed, worst if fact else min(worst, -TOLERANCES["null_damping"]), meaning, msg, t0,
                        None if passed else ce, structural=fact, joint_damping=Dq,
                        robot_joint_damping=np.asarray(robot.damping), worst=ce)


def check_optional_terms(controller) -> ControllerCheckResult:
    """Each configured optional term reported as keeping or breaking passivity."""
    t0 = time.perf_counter()
    facts = controller.passivity_facts()
    terms = {}
    broken = []
    post = facts.get("posture")
    if post is None:
        terms["posture"] = "not configured"
    elif post:
        terms["posture"] = "keeps passivity (joint-space potential, unprojected)"
    else:
        terms["posture"] = "BREAKS passivity (projected into the null space: not the gradient of a potential)"
        broken.append("posture (projected)")
    lim = facts.get("joint_limits")
    terms["joint_limits"] = "not configured" if lim is None else ("keeps passivity (potential)" if lim else "BREAKS passivity")
    if lim is False:
        broken.append("joint_limits")
    tl = facts.get("torque_limits")
    terms["torque_limits"] = "not configured" if tl is None else f"keeps passivity {tl} (see torque_saturation)"
    passed = not broken
    return check_result("optional_terms", passed, 0.0 if passed else -1.0,
                        "0 when every configured term keeps the passivity inequality, -1 otherwise",
                        "OK: every configured term keeps passivity" if passed else
                        "FAILED: " + ", ".join(broken) + " breaks the passivity inequality", t0, None, terms=terms, facts=facts)


