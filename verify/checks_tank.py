"""Controller checks for moving goals and stiffness schedules (the energy tank).

``goal_speed_limit`` applies to a controller whose goal moves in ``update`` (the default:
speed limits, with or without an :class:`~es_impedance.EnergyTank`); ``tank_ledger`` and
``tank_nonnegative`` to a controller with a tank. Without a tank moving goals and stiffness
changes are documented as outside the guarantee (an unpaid moving goal can feed energy in,
tests/test_verify_tank.py shows it), and those two report "not applicable"; a controller
whose ``set_goal`` jumps (no tank, no limits) has all three "not applicable". From the same
seeded runs
(:func:`es_impedance.closedloop.tracking.simulate_tracking`, MuJoCo, gravity on, at the certified
control rate), each with a random passive environment
(:func:`es_impedance.closedloop.random_environments.random_environment`) and a goal trajectory cycling through

* ``circle``: a slow circle (radius 5 cm, 0.2 Hz) in a random plane through the goal;
* ``steps``: 2..4 target jumps of 5..15 cm at random times;
* ``pumping``: back and forth along a random direction (amplitude 3 cm) at the closed
  loop's undamped natural frequency (:func:`es_impedance.closedloop.tracking.natural_frequency`), the
  schedule that injects the most energy into an unpaid moving goal (started at rest at the
  goal, so that any energy fed in shows);

(runs cycle pumping, steps, circle) and, in every other run, a random stiffness schedule (scale piecewise constant in
[0.5, 2], 1..3 changes):

* ``tank_ledger``: H(t) <= H(0) + err(t), H = controller storage relative to the current
  goal + environment energy + tank (the environment is passive and inside H, so this is
  H(t) <= H(0) + integral qdot^T tau_ext); err the halving estimate of the integrator error.
  Margin: min over runs and t of H(0) + err(t) - H(t) (J).
* ``tank_nonnegative``: the tank level never below zero. Margin: min_t T(t) (J).
* ``goal_speed_limit``: the goal never moved faster than max_goal_speed. Margin:
  tol + 1 - (largest speed / limit), tol = SPEED_TOLERANCE (relative rounding of the
  speed-limited step), so that the check passes exactly when its margin is >= 0, as every
  other check (and the certificate reader) reads a margin.
"""

from __future__ import annotations

import math
import time

import numpy as np

from es_impedance.closedloop.random_environments import random_environment, tool_geometry_center
from es_impedance.exceptions import ESImpedanceError
from es_impedance.closedloop.tracking import natural_frequency, simulate_tracking

from .registry import ControllerContext, budget_field, register

__all__ = ["TANK_CHECK_NAMES", "GOAL_TRAJECTORIES", "goal_trajectory", "stiffness_schedule", "run_tank_checks"]

TANK_CHECK_NAMES = ("tank_ledger", "tank_nonnegative", "goal_speed_limit")
GOAL_TRAJECTORIES = ("pumping", "steps", "circle")  # runs cycle through them in this order
SPEED_TOLERANCE = 1e-9  # relative

# the same fields as the closed-loop ledger's (verify.checks_controller): the tank checks run as many runs as long
budget_field("runs", 4, 2, doc="closed-loop ledger runs (and the tank checks' runs)")
budget_field("duration", 1.0, 0.6, unit="seconds", doc="closed-loop ledger and discrete_time run length (s)")


def _unit(rng) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def goal_trajectory(kind: str, controller, rng: np.random.Generator, duration: float):
    """(function t -> target position, description) of one goal trajectory around the
    controller's current goal (see the module docstring)."""
    c0 = controller.goal_position.copy()
    if kind == "circle":
        a = _unit(rng)
        b = np.cross(a, _unit(rng))
        b /= np.linalg.norm(b)
        r, f = 0.05, 0.2
        return (lambda t: c0 + r * (math.cos(2 * math.pi * f * t) - 1.0) * a + r * math.sin(2 * math.pi * f * t) * b,
                {"kind": kind, "radius_m": r, "frequency_hz": f, "plane": [a.tolist(), b.tolist()]})
    if kind == "steps":
        n = int(rng.integers(2, 5))
        times = np.sort(rng.uniform(0.05, 0.8, n)) * duration
        targets = [c0 + rng.uniform(0.05, 0.15) * _unit(rng) for _ in range(n)]

        def f(t):
            i = int(np.searchsorted(times, t, side="right"))
            return c0 if i == 0 else targets[i - 1]
        return f, {"kind": kind, "times_s": times.tolist(), "targets_m": [x.tolist() for x in targets]}
    if kind == "pumping":
        e = _unit(rng)
        fn = natural_frequency(controller, e)
        amp = 0.03
        return (lambda t: c0 + amp * math.sin(2 * math.pi * fn * t) * e,
                {"kind": kind, "direction": e.tolist(), "frequency_hz": fn, "amplitude_m": amp})
    raise ValueError(f"kind: expected one of {GOAL_TRAJECTORIES}, got {kind!r}")


def stiffness_schedule(rng: np.random.Generator, duration: float):
    """(function t -> scale, description): piecewise constant in [0.5, 2], 1..3 changes."""
    n = int(rng.integers(1, 4))
    times = np.sort(rng.uniform(0.1, 0.9, n)) * duration
    values = rng.uniform(0.5, 2.0, n)

    def f(t):
        i = int(np.searchsorted(times, t, side="right"))
        return 1.0 if i == 0 else float(values[i - 1])
    return f, {"times_s": times.tolist(), "scales": values.tolist()}


def _applicable(controller) -> bool:
    return bool(getattr(controller, "moves_gradually", False))


def run_tank_checks(controller, rate: float = 1000.0, seed: int = 0, runs: int = 3, duration: float = 1.0,
                    wanted=TANK_CHECK_NAMES, result=None) -> dict:
    """The tank checks of this module from one set of runs -> {name: CheckResult}
    (``result(name, passed, margin, meaning, message, t0, counterexample, **details)``
    builds another result type). The controller is restored to its state on entry."""
    if result is None:
        from .controller_base import check_result as result
    t0 = time.perf_counter()
    meanings = {
        "tank_ledger": "min over runs and t of H(0) + err(t) - H(t), H incl. the tank (J)",
        "tank_nonnegative": "min over runs and t of the tank energy (J)",
        "goal_speed_limit": "tol + 1 - largest goal speed / max_goal_speed",
    }
    wanted = [n for n in TANK_CHECK_NAMES if n in wanted]
    if not _applicable(controller):
        return {n: result(n, True, 0.0, meanings[n], "OK: not applicable (set_goal jumps: no tank and no rate "
                          "limits; moving goals are outside the guarantee)", t0, None, applicable=False)
                for n in wanted}
    out = {}
    if controller.tank is None:
        for n in ("tank_ledger", "tank_nonnegative"):
            if n in wanted:
                out[n] = result(n, True, 0.0, meanings[n], "OK: not applicable (no tank: moving goals and stiffness "
                                "changes are outside the guarantee; pass tank=EnergyTank(...) to make them passive)",
                                t0, None, applicable=False)
        wanted = [n for n in wanted if n not in out]
        if not wanted:
            return out
    robot = controller.robot
    rng = np.random.default_rng(int(seed))
    state = controller.snapshot()
    per_run, worst, worst_ce = [], math.inf, None
    min_tank, max_speed = math.inf, 0.0
    try:
        from .controller_closed_loop import goal_configuration, start_state

        q_goal = goal_configuration(controller)
        centre = tool_geometry_center(robot, q_goal)
        for i in range(runs):
            controller.restore(state)
            kind = GOAL_TRAJECTORIES[i % len(GOAL_TRAJECTORIES)]
            goal, gdesc = goal_trajectory(kind, controller, rng, duration)
            stiff, sdesc = stiffness_schedule(rng, duration) if i % 2 == 1 else (None, None)
            if kind == "pumping":  # from rest at the goal: any energy fed in shows at once
                q0, start = q_goal.copy(), {"offset_m": [0.0, 0.0, 0.0], "angle_rad": 0.0}
            else:
                q0, start = start_state(controller, rng, q_goal, max_offset=0.05, max_angle=0.1)
            env = random_environment(robot, rng, center=controller.goal_position, q0=q0, obstacle_center=centre,
                                     kinds=("spring", "wall", "obstacle"), max_elements=2)
            tr = simulate_tracking(controller, q0, goal, stiffness=stiff, duration=duration, rate=rate,
                                   environment=env)
            s = tr.summary()
            s.update(goal=gdesc, stiffness=sdesc, start=start, environment=env.describe())
            per_run.append(s)
            min_tank = min(min_tank, tr.min_tank_energy if controller.tank is not None else math.inf)
            max_speed = max(max_speed, tr.max_goal_speed)
            if tr.worst_margin < worst:
                worst = tr.worst_margin
                worst_ce = {"q0": q0, "goal": gdesc, "stiffness": sdesc, "environment": env.describe(),
                            "margin_J": tr.worst_margin, "energy_gain_J": tr.energy_gain,
                            "error_estimate_J": tr.error_estimate}
    except ESImpedanceError as exc:
        controller.restore(state)
        return out | {n: result(n, False, -1.0, meanings[n], f"FAILED: {type(exc).__name__}: {exc}", t0, None,
                                error=str(exc)) for n in wanted}
    controller.restore(state)
    kinds = sorted({r["goal"]["kind"] for r in per_run})
    if "tank_ledger" in wanted:
        ok = worst >= 0.0
        gain = max(r["energy_gain_J"] for r in per_run)
        msg = (f"OK: H(t) <= H(0) + err(t) in {runs} runs (goals: {', '.join(kinds)}; largest energy gain "
               f"{gain:.3g} J)" if ok else
               f"FAILED: the energy H (storage + environment + tank) grew {-worst:.3g} J beyond H(0) + err "
               f"(goal {worst_ce['goal']['kind']}): moving the goal or the stiffness injected energy")
        out["tank_ledger"] = result("tank_ledger", ok, worst, meanings["tank_ledger"], msg, t0,
                                    None if ok else worst_ce, runs=per_run, rate_hz=rate,
                                    tank=controller.tank is not None)
    if "tank_nonnegative" in wanted:
        ok = min_tank >= 0.0
        out["tank_nonnegative"] = result(
            "tank_nonnegative", ok, min_tank, meanings["tank_nonnegative"],
            f"OK: the tank stayed >= 0 (lowest {min_tank:.3g} J)" if ok else
            f"FAILED: the tank went negative ({min_tank:.3g} J)", t0, None, min_tank_energy_J=min_tank)
    if "goal_speed_limit" in wanted:
        lim = controller.max_goal_speed
        m = SPEED_TOLERANCE + (1.0 - max_speed / lim) if math.isfinite(lim) else 1.0
        ok = m >= 0.0
        out["goal_speed_limit"] = result(
            "goal_speed_limit", ok, m, meanings["goal_speed_limit"],
            f"OK: the goal moved at most {max_speed:.4g} m/s (limit {lim:g} m/s)" if ok else
            f"FAILED: the goal moved at {max_speed:.4g} m/s, above the limit of {lim:g} m/s", t0, None,
            max_goal_speed_m_s=max_speed, limit_m_s=lim)
    return out


# ---------------------------------------------------------------------- registry
_MEANINGS = {
    "tank_ledger": "min over runs and t of H(0) + err(t) - H(t), H = storage + environment + tank (J)",
    "tank_nonnegative": "min over runs and t of the tank energy (J)",
    "goal_speed_limit": "tol + 1 - largest goal speed / max_goal_speed (tol 1e-9; dimensionless)",
}


def _shared(ctx: ControllerContext, name: str):
    """The three checks share one set of runs: the first of them to run in a context runs
    them all (kept in the context's options under a private key)."""
    key = "__tank_checks__"
    store = ctx.options.get(key)
    if store is None or store[0] is not ctx.controller:
        b = ctx.budget
        out = run_tank_checks(ctx.controller, ctx.rate, ctx.seed_for("tank_ledger"), b.runs, b.duration)
        ctx.options[key] = store = (ctx.controller, out)
    return store[1][name]


@register("controller", "tank_ledger", budget=("runs", "duration"), margin_meaning=_MEANINGS["tank_ledger"], order=95)
def _run_tank_ledger(ctx: ControllerContext):
    return _shared(ctx, "tank_ledger")


@register("controller", "tank_nonnegative", budget=("runs", "duration"), margin_meaning=_MEANINGS["tank_nonnegative"],
          order=96)
def _run_tank_nonnegative(ctx: ControllerContext):
    return _shared(ctx, "tank_nonnegative")


@register("controller", "goal_speed_limit", budget=("runs", "duration"), margin_meaning=_MEANINGS["goal_speed_limit"],
          tolerance=SPEED_TOLERANCE, order=97)
def _run_goal_speed_limit(ctx: ControllerContext):
    return _shared(ctx, "goal_speed_limit")
