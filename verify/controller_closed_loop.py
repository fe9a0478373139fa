"""Closed-loop controller checks in MuJoCo: energy ledgers with random passive
environments, free motion (a diagnostic), the discrete-time ledger and the sample-rate
scan, torque saturation (see verify.controller).

Over 400 lines on purpose: the four closed-loop checks share the start states, the
sample-rate scan and its estimates; split, each file would import the others' helpers."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from es_impedance.closedloop.random_environments import random_environment, tool_geometry_center
from es_impedance.exceptions import ESImpedanceError, InvalidInputError
from es_impedance.closedloop.simulate import default_timestep, simulate

from .bounds import certified_bounds, sampled_extremes
from .results import plain as _plain
from .registry import check_seed
from .controller_base import ControllerCheckResult, BIG, positive_float, check_result, error_result, robot_of, axis_angle
from .divergence import DIVERGED_MARGIN_J, ClosedLoopDiverged, Divergence, is_divergence, simulate_or_diverged


def diverged_result(name: str, div: Divergence, t0: float, meaning: str, counterexample=None, margin=None,
                    **details) -> ControllerCheckResult:
    """The FAILED result of a check whose closed loop diverged: the message says so with
    the numbers (:meth:`Divergence.describe`), the margin is finite (``margin``, default
    the ledger margin :attr:`Divergence.margin_J`, J) and ``details["diverged"]`` holds the
    divergence."""
    return check_result(name, False, div.margin_J if margin is None else margin, meaning,
                        "FAILED: " + div.describe(), t0, counterexample, diverged=div.to_dict(), **details)


# ---------------------------------------------------------------------------- closed loop
def goal_configuration(controller) -> np.ndarray:
    """Joint positions (rad) with the tool at the controller's goal (q_home when the goal
    is the tool pose at home, else inverse kinematics from q_home)."""
    robot = robot_of(controller)
    p, R = robot.forward_kinematics(robot.q_home)
    if np.linalg.norm(p - controller.goal_position) < 1e-9 and np.abs(R - controller.goal_rotation).max() < 1e-9:
        return robot.q_home.copy()
    return robot.ik(controller.goal_position, controller.goal_rotation, q0=robot.q_home)


def start_state(controller, rng: np.random.Generator, q_goal: np.ndarray, max_offset=0.1, max_angle=0.3,
                 tries: int = 6) -> tuple[np.ndarray, dict]:
    """A seeded start (q0, description) off the goal: the tool displaced by up to
    ``max_offset`` m and turned by up to ``max_angle`` rad (shrinking when the inverse
    kinematics fails; after ``tries`` failures the goal configuration itself)."""
    robot = robot_of(controller)
    for i in range(tries):
        scale = 0.7**i
        d = rng.standard_normal(3)
        off = d / np.linalg.norm(d) * rng.uniform(0.3, 1.0) * max_offset * scale
        n = rng.standard_normal(3)
        ang = rng.uniform(0.0, max_angle) * scale
        R = axis_angle(n / np.linalg.norm(n), ang) @ controller.goal_rotation
        try:
            q = robot.ik(controller.goal_position + off, R, q0=q_goal, restarts=2, seed=int(rng.integers(1 << 30)))
        except InvalidInputError:
            continue
        return q, {"offset_m": off, "angle_rad": ang}
    return q_goal.copy(), {"offset_m": [0.0, 0.0, 0.0], "angle_rad": 0.0}


def check_closed_loop_ledger(controller, rate: float = 1000.0, seed: int = 0, runs: int = 4, duration: float = 1.0,
                             environments=None) -> ControllerCheckResult:
    """Energy ledger in MuJoCo with random passive environments and payloads."""
    t0 = time.perf_counter()
    name = "closed_loop_ledger"
    meaning = "min over runs and t of H(0) + err(t) - H(t) (J; 0 when H never exceeds H(0))"
    robot = robot_of(controller)
    rng = np.random.default_rng(seed)
    per_run = []
    worst, ce = math.inf, None
    sat_break = 0
    try:
        q_goal = goal_configuration(controller)
        tool_center = tool_geometry_center(robot, q_goal)
        for i in range(runs):
            q0, start = start_state(controller, rng, q_goal)
            if environments is not None:
                env = environments[i % len(environments)]
            else:
                env = random_environment(robot, rng, center=controller.goal_position, q0=q0,
                                         obstacle_center=tool_center, kinds=("spring", "wall", "obstacle"),
                                         max_elements=2)
            try:
                tr = simulate_or_diverged(controller, q0, duration=duration, rate=rate, environment=env)
            except ClosedLoopDiverged as exc:
                return diverged_result(name, exc.divergence, t0, meaning,
                                       {"q0": q0, "environment": env.describe(), "run": i}, rate_hz=rate,
                                       runs=per_run)
            s = tr.summary()
            s["start"] = start
            s["environment"] = tr.environment
            per_run.append(s)
            if tr.saturation_events and tr.worst_margin < 0:
                sat_break += 1
            if tr.worst_margin < worst:
                worst, ce = tr.worst_margin, {"q0": q0, "environment": tr.environment, "margin_J": tr.worst_margin,
                                        "energy_gain_J": tr.energy_gain, "error_estimate_J": tr.error_estimate}
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    passed = worst >= 0
    gain = max((r["energy_gain_J"] for r in per_run), default=0.0)
    err = max((r["error_estimate_J"] for r in per_run), default=0.0)
    msg = ("OK: H(t) <= H(0) + err(t) in {} runs with random passive environments (largest energy gain {:.3g} J, "
           "largest error estimate {:.3g} J)".format(runs, gain, err)
           if passed else "FAILED: the stored energy grew above its initial value by {:.3g} J (beyond the integrator's "
           "error estimate) in a passive environment".format(-worst))
    return check_result(name, passed, worst, meaning, msg, t0, None if passed else ce, rate_hz=rate, runs=per_run,
                        largest_energy_gain_J=gain, largest_error_estimate_J=err, saturated_runs_breaking=sat_break)


def predicted_time_constant(controller, q=None) -> dict:
    """Slowest translational time constant of the closed loop predicted from the certified
    bounds (a diagnostic, not a condition of the stability proof).

    Along the slowest direction the tool behaves like m x'' + b x' + k x = 0 with
    k >= k_min (certified lambda_min(Hess V_d) = min S, N/m), b <= b_max (certified
    lambda_max(D) plus the joint damping reflected to the tool, N s/m) and m <= m_max
    (lambda_max of the translational Cartesian inertia (J_p M^-1 J_p^T)^-1 at q, kg).
    The slowest mode decays with tau = b / k when over-damped (b^2 >= 4 m k), else 2 m / b (s).
    """
    robot = robot_of(controller)
    q = robot.q_home if q is None else q
    J = robot.jacobian(q)[:3]
    M = robot.mass_matrix(q)
    m_max = 1.0 / float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T)).min())
    Dj = np.asarray(controller.joint_damping, dtype=np.float64) + np.asarray(robot.damping, dtype=np.float64)
    b_joint = 1.0 / float(np.linalg.eigvalsh(J @ np.diag(1.0 / np.maximum(Dj, 1e-300)) @ J.T).min()) \
        if np.all(Dj > 0) else 0.0
    try:
        b = certified_bounds(controller.policy)
        k_min, d_max = b.stiffness_min, b.damping_max
    except Exception:  # noqa: BLE001 - not an ESPolicy: no certified bounds
        return {"time_constant_s": None, "reason": "no certified bounds (not an ESPolicy)"}
    b_max = d_max + b_joint
    if not (k_min > 0 and math.isfinite(b_max)):
        return {"time_constant_s": None, "reason": "certified bounds are not finite"}
    tau = b_max / k_min if b_max * b_max >= 4.0 * m_max * k_min else 2.0 * m_max / b_max
    return {"time_constant_s": float(tau), "stiffness_min_N_per_m": float(k_min), "damping_max_N_s_per_m": float(b_max),
            "inertia_max_kg": float(m_max), "overdamped": bool(b_max * b_max >= 4.0 * m_max * k_min)}


_FREE_MOTION_TOL = 1e-9


def check_free_motion(controller, rate: float = 1000.0, seed: int = 0, duration: float = 3.0,
                      position_tol: float = 0.01, orientation_tol: float = 0.05) -> ControllerCheckResult:
    """Free motion from an offset start, no environment.

    Pass/fail uses only what the stability proof implies for every correct controller,
    however soft: the storage V(q, qdot) never rises above V(0) (relative tolerance 1e-9)
    and has decreased by the end of the run. How close the tool gets (final errors against
    ``position_tol`` / ``orientation_tol``, the settling time) and the slowest time
    constant predicted from the certified bounds (:func:`predicted_time_constant`) are
    reported as diagnostics: convergence speed is not a condition of the proof.
    """
    t0 = time.perf_counter()
    name = "free_motion_convergence"
    meaning = ("min((V(0) (1 + 1e-9) - max_t V(t)) / V(0), (V(0) - V(T)) / V(0)), V the controller's storage "
               "(dimensionless; >= 0: the storage never rose and has decreased)")
    rng = np.random.default_rng(check_seed(seed, "free_motion_convergence:start"))
    try:
        q_goal = goal_configuration(controller)
        q0, start = start_state(controller, rng, q_goal)
        tr = simulate_or_diverged(controller, q0, duration=duration, rate=rate, error_estimate=None)
        pred = predicted_time_constant(controller, q_goal)
    except ClosedLoopDiverged as exc:
        # dimensionless margin: -1, the storage rose by at least V(0) (it went to infinity)
        return diverged_result(name, exc.divergence, t0, meaning, {"q0": q0}, margin=-1.0, diagnostic=True,
                               start=start,
                               duration_s=duration, rate_hz=rate)
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    V = np.asarray(tr.storage, dtype=np.float64)
    V0 = float(V[0])
    if V0 > 0:
        rise = (V0 * (1 + _FREE_MOTION_TOL) - float(V.max())) / V0
        drop = (V0 - float(V[-1])) / V0
        margin = min(rise, drop)
    else:  # started at rest at the goal: nothing can decrease, nothing may rise
        margin = -float(V.max())
    ep, eR = float(tr.position_error[-1]), float(tr.orientation_error[-1])
    ok = (tr.position_error <= position_tol) & (tr.orientation_error <= orientation_tol)
    settle = None
    if ok[-1]:
        bad = np.flatnonzero(~ok)
        settle = float(tr.times[bad[-1] + 1]) if bad.size else 0.0
    passed = margin >= 0
    tau = pred.get("time_constant_s")
    diag = ("after {:g} s the tool is {:.3g} mm / {:.3g} rad from the goal (started {:.3g} mm / {:.3g} rad){}; "
            "predicted slowest time constant {}".format(
                duration, ep * 1e3, eR, float(tr.position_error[0]) * 1e3, float(tr.orientation_error[0]),
                "" if settle is None else f", within {position_tol * 1e3:g} mm / {orientation_tol:g} rad from {settle:.3g} s",
                "n/a" if tau is None else f"{tau:.3g} s"))
    if passed:
        msg = "OK: the storage decreased from {:.3g} J to {:.3g} J and never rose; {}".format(V0, float(V[-1]), diag)
    else:
        msg = "FAILED: the storage rose from {:.3g} J to {:.3g} J (max {:.3g} J) in free motion; {}".format(
            V0, float(V[-1]), float(V.max()), diag)
    return check_result(name, passed, margin, meaning, msg, t0,
                        None if passed else {"q0": q0, "storage_start_J": V0, "storage_max_J": float(V.max()),
                                             "storage_end_J": float(V[-1])},
                        diagnostic=True, start=start, initial_position_error_m=float(tr.position_error[0]),
                        initial_orientation_error_rad=float(tr.orientation_error[0]), final_position_error_m=ep,
                        final_orientation_error_rad=eR, settling_time_s=settle, position_tol_m=position_tol,
                        orientation_tol_rad=orientation_tol, duration_s=duration, rate_hz=rate,
                        storage_start_J=V0, storage_end_J=float(V[-1]), storage_max_J=float(V.max()),
                        predicted=pred, energy_gain_J=tr.energy_gain)


# ---------------------------------------------------------------------------- discrete time
@dataclass
class RateScan:
    """Sample rates tried (Hz), their ledger margins (J, the worst over the perturbed
    starts), whether each held, the highest rate found breaking and the lowest holding
    rate, the starts used and the analytic estimates from the certified bounds.

    ``stated_rate`` / ``stated_margin``: the rate asked for and its margin (the first
    entry); ``holding_above``: when the stated rate breaks, the lowest rate above it found
    holding (the scan goes up by factors of 2, at most ``up_steps`` times), else None."""

    rates: list
    margins: list
    holds: list
    notes: list
    breaking_rate: float | None
    lowest_holding_rate: float | None
    estimates: dict
    min_rate: float = 0.0
    stated_rate: float = 0.0
    stated_margin: float = 0.0
    starts: list = field(default_factory=list)
    holding_above: float | None = None
    stated_divergence: dict | None = None

    def to_dict(self) -> dict:
        return _plain({"rates_hz": self.rates, "margins_J": self.margins, "holds": self.holds, "notes": self.notes,
                       "min_rate_hz": self.min_rate, "stated_rate_hz": self.stated_rate,
                       "stated_margin_J": self.stated_margin, "starts": self.starts,
                       "breaking_rate_hz": self.breaking_rate, "lowest_holding_rate_hz": self.lowest_holding_rate,
                       "holding_above_hz": self.holding_above, "estimates": self.estimates,
                       "stated_divergence": self.stated_divergence})


def critical_rate_estimates(controller, q=None) -> dict:
    """Sample rates below which a sampled spring is expected to lose passivity / stability.

    k: translational stiffness, certified (lambda_max of Hess V_d over all x) and sampled;
    m_min = lambda_min of the translational Cartesian inertia (J_p M^-1 J_p^T)^-1 at q;
    b_min = the certified lower bound of D plus the joint damping (controller D_q and the
    robot's D_joint) reflected to the tool, 1 / lambda_max(J_p (D_q + D_joint)^-1 J_p^T).
    Nyquist: f = sqrt(k / m_min) / pi (two samples per period of the fastest mode);
    Colgate-Schenkel: a ZOH spring k with damping b is passive if b > k T / 2, f = k / (2 b).
    """
    robot = robot_of(controller)
    q = robot.q_home if q is None else q
    J = robot.jacobian(q)[:3]
    M = robot.mass_matrix(q)
    m_min = 1.0 / float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T)).max())
    Dj = np.asarray(controller.joint_damping) + np.asarray(robot.damping)
    b_joint = 1.0 / float(np.linalg.eigvalsh(J @ np.diag(1.0 / np.maximum(Dj, 1e-300)) @ J.T).max()) if np.all(Dj > 0) else 0.0
    pol = controller.policy
    try:
        b = certified_bounds(pol)
        k_cert, d_min = b.stiffness_max, b.damping_min
    except Exception:  # noqa: BLE001 - not an ESPolicy: no certified bounds
        k_cert, d_min = math.inf, 0.0
    k_samp = float(sampled_extremes(pol, n=1024, seed=0)["stiffness_max"]) if hasattr(pol, "potential_hessian") else k_cert
    b_min = d_min + b_joint

    def est(k):
        return (math.sqrt(k / m_min) / math.pi if math.isfinite(k) else BIG,
                k / (2 * b_min) if b_min > 0 and math.isfinite(k) else BIG)

    nc, cc = est(k_cert)
    ns, cs = est(k_samp)
    return {"stiffness_certified_N_per_m": k_cert, "stiffness_sampled_N_per_m": k_samp, "m_min_kg": m_min,
            "damping_min_N_s_per_m": b_min, "policy_damping_min_N_s_per_m": d_min,
            "joint_damping_at_tool_N_s_per_m": b_joint, "nyquist_rate_certified_hz": nc,
            "colgate_rate_certified_hz": cc, "nyquist_rate_sampled_hz": ns, "colgate_rate_sampled_hz": cs}


_RUNAWAY_J = 1.0  # J: a stress run whose energy grows by this much has clearly broken the ledger
#: tool speeds (m/s) of the perturbed starts after the first, cycled
_START_SPEEDS = (0.5, 0.3, 0.1)


def _stress_rng(seed: int) -> np.random.Generator:
    """The stress run's generator: the same for the scan and the single-rate check."""
    return np.random.default_rng(check_seed(seed, "discrete_time:stress"))


def _stress_state(controller, rng, q_goal, speed=0.2):
    robot = robot_of(controller)
    J = robot.jacobian(q_goal)
    d = rng.standard_normal(3)
    v6 = np.concatenate([speed * d / np.linalg.norm(d), np.zeros(3)])
    return q_goal, np.linalg.pinv(J) @ v6


def perturbed_starts(controller, seed: int = 0, count: int = 4, q_goal=None) -> list[tuple[np.ndarray, np.ndarray, dict]]:
    """The starts of the discrete-time check, the same at every rate: (q0, qdot0, what).

    Start 0 is the sampling-stress start (the goal configuration, tool speed 0.2 m/s in a
    seeded direction); start i >= 1 moves the tool at 0.5, 0.3, 0.1, ... m/s (cycled) in a
    seeded random direction, from the goal configuration (i odd) or from an offset pose of
    <= 0.1 m / 0.3 rad (i even): a sampled spring injects energy along some directions and
    phases and not others, so one start can hold where another breaks."""
    count = max(int(count), 1)
    q_goal = goal_configuration(controller) if q_goal is None else q_goal
    rng = _stress_rng(seed)
    q0, qd0 = _stress_state(controller, rng, q_goal)
    out = [(q0, qd0, {"start": 0, "pose": "goal", "tool_speed_m_per_s": 0.2})]
    more = np.random.default_rng(check_seed(seed, "discrete_time:starts"))
    for i in range(1, count):
        speed = _START_SPEEDS[(i - 1) % len(_START_SPEEDS)]
        if i % 2 == 1:
            q, pose = q_goal, {"pose": "goal"}
        else:
            q, off = start_state(controller, more, q_goal)
            pose = {"pose": "offset", "offset_m": np.asarray(off["offset_m"]).tolist(), "angle_rad": off["angle_rad"]}
        _, qd = _stress_state(controller, more, q, speed=speed)
        out.append((q, qd, {"start": i, **pose, "tool_speed_m_per_s": speed}))
    return out


def _ledger_at_rate(controller, q0, qdot0, rate, duration, error_estimate="halving", locate=False):
    """(margin J, note, trajectory or None, Divergence or None) of one run. A run that
    diverges has the finite margin -DIVERGED_MARGIN_J (``locate``: the located
    :class:`Divergence`'s margin, found by bisection) and a note saying so."""
    kw = dict(duration=duration, rate=rate, stop_on_energy_gain=_RUNAWAY_J, error_estimate=error_estimate)
    try:
        if locate:
            tr = simulate_or_diverged(controller, q0, qdot0, **kw)
        else:
            tr = simulate(controller, q0, qdot0, **kw)
    except ClosedLoopDiverged as exc:
        div = exc.divergence
        return div.margin_J, f"diverged after {div.steps} steps", None, div
    except ESImpedanceError as exc:
        if not is_divergence(exc):
            raise
        return -DIVERGED_MARGIN_J, "diverged", None, None
    note = "stopped early" if tr.stopped_early else ""
    return tr.worst_margin, note, tr, None


def ledger_over_starts(controller, starts, rate: float, duration: float, screen: bool = False,
                       divergences: list | None = None) -> tuple[float, str]:
    """The worst ledger margin (J) at ``rate`` over ``starts`` (stops at the first start
    that breaks) and a note naming it.

    ``divergences``: a list that receives the located :class:`~verify.divergence.Divergence`
    of a full run that diverged (located by bisection only when a list is given; a
    diverged run's margin is finite either way, see :mod:`verify.divergence`).

    ``screen``: each start is first run for duration / 2 without the halving rerun (err =
    0, a third of the cost): a screen that holds counts as holding; one that breaks is
    confirmed by the full run (``duration``, halving error estimate), whose margin counts."""
    worst, note = math.inf, ""
    for q0, qd0, what in starts:
        div = None
        if screen:
            m, n, _, _ = _ledger_at_rate(controller, q0, qd0, rate, 0.5 * duration, error_estimate=None)
            if m < 0:
                m, n, _, div = _ledger_at_rate(controller, q0, qd0, rate, duration, locate=divergences is not None)
        else:
            m, n, _, div = _ledger_at_rate(controller, q0, qd0, rate, duration, locate=divergences is not None)
        if m < 0 and divergences is not None and div is not None:
            divergences.append(div)
        if m < worst:
            worst = m
            if m < 0:
                note = f"start {what['start']} breaks" + (f" ({n})" if n else "")
        if m < 0:
            break
    return float(worst), note


def scan_sample_rates(controller, rate: float = 1000.0, seed: int = 0, min_rate: float = 20.0, duration: float = 1.0,
                      factor: float = math.sqrt(2.0), bisections: int = 3, starts: int = 3,
                      up_steps: int = 4, screen: bool = True) -> RateScan:
    """Scan sample rates from ``rate`` downwards (rate, rate / factor, ... >= min(min_rate,
    rate)) with the same ``starts`` perturbed starts at each rate (:func:`perturbed_starts`;
    a rate holds when the ledger holds from every start); bisect (log scale) between the
    lowest holding and the highest breaking rate. Any rate > 0 is accepted: below
    ``min_rate`` only the stated rate is run. When the stated rate breaks, rates above it
    (x2, at most ``up_steps``) are tried for the lowest one that holds.

    The stated rate is run in full (``duration``, halving error estimate: it decides the
    check); the other rates are screened (:func:`ledger_over_starts`; a break is always
    confirmed in full). When a break is found below the stated rate, the lowest holding
    rate is then confirmed in full (moving up the holding rates until one is), so a
    reported boundary is a full-strength result; "holds down to min_rate" is screened
    (the notes say which). ``screen=False`` runs every rate in full (with ``starts=1``:
    a scan of the nominal start only). Ledger margin as in simulate()."""
    rate = positive_float(rate, "rate", unit="Hz")
    min_rate = positive_float(min_rate, "min_rate", unit="Hz")
    duration = positive_float(duration, "duration", unit="s")
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 1.0):
        raise InvalidInputError(f"factor: expected a finite number > 1, got {factor!r}")
    for label, v in (("bisections", bisections), ("up_steps", up_steps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InvalidInputError(f"{label}: expected an integer >= 0, got {v!r}")
    if isinstance(starts, bool) or not isinstance(starts, (int, np.integer)) or starts < 1:
        raise InvalidInputError(f"starts: expected an integer >= 1, got {starts!r}")
    q_goal = goal_configuration(controller)
    begin = perturbed_starts(controller, seed, starts, q_goal)
    rates, margins, holds, notes = [], [], [], []
    stated_div: list = []

    def run(r, screened=True):
        screened = screened and screen
        m, note = ledger_over_starts(controller, begin, r, duration, screen=screened,
                                     divergences=stated_div if not rates else None)
        note = ("screened; " if screened and m >= 0 else "") + note
        rates.append(float(r)); margins.append(float(m)); holds.append(bool(m >= 0)); notes.append(note.strip("; "))
        return m >= 0

    floor = min(min_rate, rate)
    r = float(rate)
    hold_r, break_r = None, None
    first = True
    while r >= floor * (1 - 1e-9):
        if run(r, screened=not first):
            hold_r = r
            r /= factor
        else:
            break_r = r
            break
        first = False
    if break_r is not None and hold_r is not None:
        for _ in range(bisections):
            mid = math.sqrt(hold_r * break_r)
            if run(mid):
                hold_r = mid
            else:
                break_r = mid
    # where a break was found below the stated rate, confirm the lowest holding rate in
    # full (the stated rate already is): the boundary the scan reports
    while break_r is not None and hold_r is not None and hold_r != float(rate):
        if run(hold_r, screened=False):
            break
        break_r = hold_r if break_r is None else max(break_r, hold_r)
        higher = sorted({x for x, ok in zip(rates, holds) if ok and x > hold_r})
        hold_r = higher[0] if higher else None
    above = None
    if hold_r is None:  # the stated rate breaks: how fast would it have to run?
        r = float(rate)
        for _ in range(up_steps):
            r *= 2.0
            if run(r, screened=False):
                above = r
                break
    return RateScan(rates, margins, holds, notes, break_r, hold_r, critical_rate_estimates(controller, q_goal), floor,
                    float(rate), margins[0], [w for _, _, w in begin], above,
                    stated_div[0].to_dict() if stated_div else None)


def check_discrete_time(controller, rate: float = 1000.0, seed: int = 0, duration: float = 1.0, scan: bool = True,
                        min_rate: float = 20.0, starts: int = 3, screen: bool = True) -> ControllerCheckResult:
    """Ledger at ``rate`` from ``starts`` perturbed starts (:func:`perturbed_starts`), plus
    the rate scan (:func:`scan_sample_rates`); the analytic estimates from the certified
    bounds (Nyquist, Colgate-Schenkel) are reported next to the simulated rates."""
    t0 = time.perf_counter()
    name = "discrete_time"
    meaning = "worst ledger margin min_t H(0) + err(t) - H(t) (J) at the given rate over the perturbed starts"
    try:
        rate = positive_float(rate, "rate", unit="Hz")
        if scan:
            sc = scan_sample_rates(controller, rate, seed, min_rate=min_rate, duration=duration, starts=starts,
                                   screen=screen)
            margin = sc.stated_margin
            scan_d = sc.to_dict()
            est = sc.estimates
        else:
            begin = perturbed_starts(controller, seed, starts)
            found: list = []
            margin, _ = ledger_over_starts(controller, begin, rate, duration, divergences=found)
            scan_d = None
            est = None
            diverged = found[0].to_dict() if found else None
    except ESImpedanceError as exc:
        return error_result(name, exc, t0, meaning)
    if scan_d is not None:
        diverged = scan_d.get("stated_divergence")
    passed = margin >= 0
    n = max(int(starts), 1)
    if passed:
        msg = "OK: the ledger holds at {:g} Hz from {} perturbed starts".format(rate, n)
    elif diverged is not None:
        msg = "FAILED: {} (worst of {} perturbed starts)".format(Divergence(**diverged).describe(), n)
    else:
        msg = "FAILED: the energy ledger breaks at the sample rate {:g} Hz (margin {:.3g} J, worst of {} perturbed " \
              "starts)".format(rate, margin, n)
    if scan_d is not None:
        low, br, up = scan_d["lowest_holding_rate_hz"], scan_d["breaking_rate_hz"], scan_d["holding_above_hz"]
        if low is not None:
            msg += "; simulated: lowest rate holding {:.4g} Hz, {}".format(
                low, "no rate >= {:g} Hz breaks".format(scan_d["min_rate_hz"]) if br is None else f"breaks at {br:.4g} Hz")
        else:
            msg += "; simulated: {}".format("holds again at {:.4g} Hz".format(up) if up is not None else
                                            "no rate up to {:.4g} Hz holds".format(max(scan_d["rates_hz"])))
        msg += ("; certified-bound estimates (analytic, not simulated: the translational spring at the tool only, "
                "not the rotational and joint damping on light joints): passive above {} Hz (Colgate), stable above "
                "{} Hz (Nyquist); the simulated rates decide").format(
            _rate_text(est["colgate_rate_certified_hz"]), _rate_text(est["nyquist_rate_certified_hz"]))
    det = {"rate_hz": rate, "timestep_s": default_timestep(rate), "duration_s": duration, "starts": n}
    if diverged is not None:
        det["diverged"] = diverged
    if scan_d is not None:
        det["scan"] = scan_d
    return check_result(name, passed, margin, meaning, msg, t0, None if passed else {"rate_hz": rate}, **det)


def _rate_text(x) -> str:
    x = float(x)
    return "?" if not math.isfinite(x) or x >= BIG else f"{x:.4g}"


def check_torque_saturation(controller, pointwise: ControllerCheckResult | None,
                             ledger: ControllerCheckResult | None) -> ControllerCheckResult:
    t0 = time.perf_counter()
    limits = getattr(controller, "torque_limits", None)
    sat_viol = int(pointwise.details.get("saturated_violations", 0)) if pointwise else 0
    sat_samples = int(pointwise.details.get("saturated_samples", 0)) if pointwise else 0
    runs = ledger.details.get("runs", []) if ledger else []
    events = sum(int(r.get("saturation_events", 0)) for r in runs)
    exceed = sum(int(r.get("actuator_limit_exceedances", 0)) for r in runs)
    broke = int(ledger.details.get("saturated_runs_breaking", 0)) if ledger else 0
    passed = sat_viol == 0 and broke == 0
    msg = ("OK: " + ("not applicable (no torque limits configured)" if limits is None else
                     f"{events} saturated control samples in closed loop, none broke the ledger")
           if passed else "FAILED: torque saturation broke passivity ({} pointwise violations at saturated states, "
           "{} closed-loop runs)".format(sat_viol, broke))
    if exceed:
        msg += f"; {exceed} control samples exceeded the robot's actuator range (would clip on the arm)"
    return check_result("torque_saturation", passed, 0.0 if passed else -1.0,
                        "0 when saturation never broke passivity, -1 otherwise", msg, t0, None,
                        torque_limits_configured=limits is not None, closed_loop_saturation_events=events,
                        actuator_range_exceedances=exceed, pointwise_saturated_samples=sat_samples,
                        pointwise_saturated_violations=sat_viol, saturated_runs_breaking=broke,
                        **({"applicable": False} if limits is None else {}))


