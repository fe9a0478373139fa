"""The compiled goal step (es_impedance.control.goal_step_kernel.update_step: goal advance, exact tank
payments with the partial step and its re-check, stiffness payment, law, feed-forward
payment, credit; one compiled call per update) equals its numpy twin
(GoalMotion._update_reference: Pinocchio log3/exp3, the policy's numpy potential and
action, the EnergyTank methods) step by step, over random goal trajectories, stiffness
schedules and tank levels. Each scenario also asserts that the branches it is meant to
exercise were taken (tank dry mid-step, target reached mid-step, zero-length moves, the
re-check refusing a partial rotation, feed-forward dropped, partial stiffness increase),
so the comparison is never vacuous."""

import math

import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
from es_impedance.control import goal_step_kernel as _goal_step
from es_impedance.control.controller import CartesianESController, JointLimitTerm, PostureTerm
from es_impedance.robots import load_robot

DT = 1e-3
TOL = 1e-12  # relative to the quantity's scale (and absolute for quantities of order 1)


@pytest.fixture(scope="module")
def arm():
    return load_robot("yumi_right")


def policy(seed=0):
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=seed, eta_init=80.0, eta_bounds=(1e-3, 1e4), d_min=5.0)
    pi.set_params(pi.get_params() + 0.3 * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def pair(arm, tank, **kw):
    """(compiled, reference) controllers with the same policy and equal, separate tanks."""
    pi = policy()
    out = []
    for _ in range(2):
        t = None if tank is None else es.EnergyTank(*tank)
        out.append(CartesianESController(arm, pi, tank=t, **kw))
    assert out[0]._uses_kernel()
    return out


def close(a, b, name, k):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    scale = max(1.0, float(np.abs(b).max()))
    err = float(np.abs(a - b).max())
    assert err <= TOL * scale, f"step {k}: {name} differs by {err:.3g} (scale {scale:.3g})"


def compare(fast, ref, k):
    for name in ("goal_position", "goal_rotation", "target_position", "_aux"):
        close(getattr(fast, name), getattr(ref, name), name, k)
    close(fast._v_ref * DT, ref._v_ref * DT, "goal step (v_ref dt)", k)
    close(fast.stiffness_scale, ref.stiffness_scale, "stiffness_scale", k)
    assert (fast._goal_settled, fast._rot_moving) == (ref._goal_settled, ref._rot_moving), f"step {k}: flags"
    fi, ri = fast.last_update, ref.last_update
    assert fi.feedforward == ri.feedforward, f"step {k}: feed-forward on/off differs"
    for f in ("goal_fraction", "goal_cost", "stiffness_cost", "feedforward_cost", "credited", "tank_energy"):
        if not (math.isnan(getattr(ri, f))):
            close(getattr(fi, f), getattr(ri, f), f, k)
    if ref.tank is not None:
        assert fast.tank.refused == ref.tank.refused, f"step {k}: refusals differ"
        close(fast.tank._s, ref.tank._s, "tank state", k)  # energy, counters


def rotation(max_angle, axis=None):
    """Random rotations of at most max_angle (rad) about random axes (or about ``axis``):
    two of them differ by less than 2 max_angle, kept below 154 deg so that both log3
    implementations are in their well-conditioned range."""
    def draw(rng):
        a = rng.normal(size=3) if axis is None else np.asarray(axis, dtype=np.float64)
        return pin.exp3(a / np.linalg.norm(a) * rng.uniform(0.0, max_angle))
    return draw


def run(arm, fast, ref, steps, seed, events, target_rotation=None, reach=0.03, speed=0.4, rot_jitter=0.25,
        rates=(0.01, 0.01, 0.005)):
    """Drive both controllers through the same states, goals and stiffness schedule,
    comparing after every step; count the branches taken in ``events``."""
    rng = np.random.default_rng(seed)
    p0, R0 = fast.goal_position.copy(), fast.goal_rotation.copy()
    phase = rng.uniform(0, 2 * np.pi, size=arm.nq)
    for k in range(steps):
        t = k * DT
        q = np.clip(arm.q_home + rot_jitter * np.sin(3.0 * t + phase), arm.lower, arm.upper)
        qd = rng.normal(scale=speed, size=arm.nq)
        r = rng.random()
        new_target, zero_move, new_scale = np.cumsum(rates)  # per-step probabilities
        if r < new_target:  # a new random target (position, sometimes rotation)
            p = p0 + rng.uniform(-reach, reach, size=3)
            R = target_rotation(rng) @ R0 if (target_rotation is not None and rng.random() < 0.5) else None
            for c in (fast, ref):
                c.set_goal(p, R)
        elif r < zero_move:  # zero-length move: the target is the current goal
            for c in (fast, ref):  # (each its own: they agree to rounding, not bit for bit)
                c.set_goal(c.goal_position.copy(), c.goal_rotation.copy())
        elif r < new_scale:  # a new stiffness target
            ks = float(rng.choice([0.4, 0.8, 1.5, 3.0, 6.0]))
            for c in (fast, ref):
                c.set_stiffness_scale(ks)
        settled_before = fast._goal_settled
        remaining = float(np.linalg.norm(fast.target_position - fast.goal_position))
        T_before = None if fast.tank is None else fast.tank.energy
        ks_before, kt = fast.stiffness_scale, fast.target_stiffness_scale
        tau_f = fast._update(q, qd, DT)
        q_r, qd_r = ref._check_state(q, qd)
        tau_r = ref._update_reference(q_r, qd_r, DT)
        close(tau_f, tau_r, "tau", k)
        compare(fast, ref, k)
        info = fast.last_update
        if not settled_before:
            if 0.0 < info.goal_fraction < 1.0:
                events["tank dry mid-step"] += 1
            if remaining == 0.0 and not fast._rot_moving:
                events["zero-length move"] += 1
            elif 0.0 < remaining <= fast.max_goal_speed * DT and info.goal_fraction == 1.0:
                events["target reached mid-step"] += 1  # a step shorter than the speed limit allows
            if info.goal_fraction == 0.0 and T_before is not None and T_before > 1e-6:
                events["re-check refused the partial step"] += 1
            if fast.feedforward and info.goal_fraction > 0.0 and not info.feedforward and fast._v_ref.any():
                events["feed-forward dropped"] += 1
        if ks_before != kt and T_before is not None and ks_before < fast.stiffness_scale < kt:
            events["partial stiffness increase"] += 1
        if ks_before != kt and abs(fast.stiffness_scale - ks_before) == pytest.approx(fast.max_stiffness_rate * DT,
                                                                                       rel=1e-9):
            events["stiffness rate limited"] += 1  # a step of exactly the rate limit
        assert abs(fast.stiffness_scale - ks_before) <= fast.max_stiffness_rate * DT * (1 + 1e-12)


SCENARIOS = {
    # translation and stiffness through a small tank with feed-forward
    # (stiffness targets at once: max_stiffness_rate inf)
    "translation": dict(tank=(0.3, 0.15), kw=dict(max_goal_speed=0.5, feedforward=True, max_stiffness_rate=math.inf),
                        run={}, expect={"tank dry mid-step", "target reached mid-step", "zero-length move",
                                        "partial stiffness increase", "feed-forward dropped"}),
    # the same at the default stiffness rate limit (1 / s): the scale ramps, paid per step
    "stiffness rate": dict(tank=(0.3, 0.15), kw=dict(max_goal_speed=0.5, feedforward=True), run={},
                           expect={"target reached mid-step", "zero-length move", "stiffness rate limited"}),
    # goal rotations only (about one axis, up to 143 deg) with a weak rotational spring: the
    # goal swings more than 90 deg from the tool, where V_rot = k_rot (1 - cos) is concave
    # along the geodesic, so the partial step s = T / dV costs MORE than T (the re-check
    # must refuse it)
    "rotation": dict(tank=(0.15, 0.12, 0.05), kw=dict(rot_stiffness=0.1, max_goal_speed=0.3,
                                                      max_goal_angular_speed=20.0),
                     run=dict(target_rotation=rotation(2.5, axis=[0.0, 0.0, 1.0]), reach=0.0,
                              rates=(0.003, 0.003, 0.0)),
                     expect={"zero-length move", "re-check refused the partial step"}),
    # optional joint-space terms and torque limits around the same step
    "extras": dict(tank=(1.0, 0.5), kw=dict(max_goal_speed=0.5, max_goal_angular_speed=10.0, feedforward=True,
                                            posture=PostureTerm(1.0), joint_limits=JointLimitTerm(0.2, 5.0),
                                            torque_limits="robot"),
                   run=dict(target_rotation=rotation(1.2)),
                   expect={"tank dry mid-step", "zero-length move", "feed-forward dropped"}),
    # speed limits without a tank: the goal moves unpaid (outside the guarantee), same step
    "no tank": dict(tank=None, kw=dict(max_goal_speed=0.5, max_goal_angular_speed=10.0, feedforward=True),
                    run=dict(target_rotation=rotation(1.2)), expect={"target reached mid-step", "zero-length move"}),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_compiled_goal_step_equals_the_numpy_twin(arm, name):
    sc = SCENARIOS[name]
    fast, ref = pair(arm, sc["tank"], **sc["kw"])
    events = dict.fromkeys(("tank dry mid-step", "target reached mid-step", "zero-length move",
                            "re-check refused the partial step", "feed-forward dropped",
                            "partial stiffness increase", "stiffness rate limited"), 0)
    if name == "rotation":  # swing the goal rotation far from the tool first
        R_far = pin.exp3(np.array([0.0, 0.0, 2.5])) @ fast.goal_rotation
        for c in (fast, ref):
            c.set_goal(c.goal_position, R_far)
    run(arm, fast, ref, 700, seed=sorted(SCENARIOS).index(name), events=events, **sc["run"])
    missing = {e for e in sc["expect"] if events[e] == 0}
    assert not missing, f"{name}: branches never taken: {missing} ({events})"


def test_log3_exp3_match_pinocchio():
    """The kernel's rotation log/exp (geodesic goal steps) against Pinocchio's, across
    angles from 0 to just below pi (both branches of the log)."""
    rng = np.random.default_rng(0)
    phi = np.empty(3)
    E = np.empty((3, 3))
    for angle in [0.0, 1e-9, 1e-5, 1e-3, 0.3, 1.5, 2.5, 2.8, 3.0, 3.1, 3.14]:
        for _ in range(5):
            axis = rng.normal(size=3)
            v = axis / np.linalg.norm(axis) * angle
            _goal_step._exp3(v, E)
            assert np.abs(E - pin.exp3(v)).max() <= 1e-14
            _goal_step._log3(pin.exp3(v), phi)
            assert np.abs(phi - v).max() <= (1e-13 if angle < 3.0 else 1e-9)


def test_nonfinite_state_raises_before_the_goal_or_tank_change(arm):
    c = CartesianESController(arm, policy(), tank=es.EnergyTank(1.0), max_goal_speed=0.2)
    c.set_goal(c.goal_position + [0.0, 0.05, 0.0])
    before = c._motion_state()
    for q, qd in ((np.full(7, np.nan), np.zeros(7)), (arm.q_home, np.full(7, np.inf))):
        with pytest.raises(es.NonFiniteOutputError):
            c._update(np.asarray(q, dtype=np.float64), qd, DT)
        after = c._motion_state()
        after["ms"][_goal_step.M_DT] = before["ms"][_goal_step.M_DT]  # the input dt is stored first
        assert np.array_equal(after["ms"], before["ms"]) and np.array_equal(after["tank"], before["tank"])
        assert np.array_equal(after["goal"][0], before["goal"][0])


def test_set_goal_fast_path_equals_the_checked_path(arm):
    """set_goal's compiled check (float64 arrays, the streaming case) leaves the same
    targets and flags as the general path (lists, converted and checked in numpy), copies
    its input, and sends every malformed array to the general path's named errors."""
    pi = policy()
    fast, slow = (CartesianESController(arm, pi, tank=es.EnergyTank(1.0), max_goal_angular_speed=0.5) for _ in range(2))
    p0, R0 = fast.goal_position.copy(), fast.goal_rotation.copy()
    R1 = pin.exp3(np.array([0.2, 0.0, 0.1])) @ R0
    q, qd = arm.q_home, np.zeros(7)
    for p, R in ((p0 + [0.0, 0.01, 0.0], None), (p0, R1), (p0 + [0.01, 0.0, 0.0], None), (p0, R0), (p0, R0)):
        fast.set_goal(np.array(p), None if R is None else np.array(R))
        slow.set_goal(list(p), None if R is None else R.tolist())
        for name in ("target_position", "target_rotation", "goal_position", "goal_rotation"):
            assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
        assert (fast._goal_settled, fast._rot_moving) == (slow._goal_settled, slow._rot_moving)
        for c in (fast, slow):
            for _ in range(3):
                c.update(q, qd, DT)
    p = p0 + [0.0, 0.02, 0.0]
    fast.set_goal(p)
    p[1] += 0.5  # the caller's array changes afterwards: the target does not
    assert fast.target_position[1] == pytest.approx(p0[1] + 0.02)
    before = fast._motion_state()
    bad_R = np.array(R0)
    bad_R[0, 0] += 1e-3
    for args, name in (((p0 + [np.nan, 0.0, 0.0],), "position"), ((p0 + [5.0, 0.0, 0.0],), "position"),
                       ((p0, bad_R), "rotation"), ((p0, -np.array(R0)), "rotation"),
                       ((p0, np.full((3, 3), np.inf)), "rotation")):
        with pytest.raises(es.InvalidInputError, match=name):
            fast.set_goal(*args)
    after = fast._motion_state()
    assert np.array_equal(after["ms"], before["ms"]) and np.array_equal(after["target"][0], before["target"][0])


def test_the_compiled_tank_never_goes_negative(arm):
    """T >= 0 always: a payment that overdraws the tank by less than the rounding allowance
    (ROUNDING = 1e-12 J) is made and empties the tank to exactly 0, never to -0.5e-12 J;
    through the kernel's own withdrawal, its numpy twin, and a whole compiled update whose
    full goal step costs exactly 0.5e-12 J more than the tank holds. Fails when the
    kernel's (or the twin's) never-negative clamp is removed."""
    level, over = 0.3, 0.5e-12
    assert over < _goal_step.ROUNDING
    compiled, twin = es.EnergyTank(1.0, level), es.EnergyTank(1.0, level)
    assert _goal_step._tank_withdraw(compiled._s, level + over) and twin.withdraw(level + over)
    assert compiled.energy == twin.energy == 0.0
    assert compiled.withdrawn == twin.withdrawn == level + over and compiled.refused == twin.refused == 0
    assert not _goal_step._tank_withdraw(compiled._s, 2.0 * _goal_step.ROUNDING)  # beyond: refused, T kept
    assert compiled.energy == 0.0 and compiled.refused == 1

    # a goal step that lands exactly on the tank's level (0.5e-12 J short of its cost)
    pi = policy()
    q, qd = arm.q_home, np.zeros(arm.nq)  # at rest: no dissipation credit in the step

    def one_step(tank):
        c = CartesianESController(arm, pi, tank=tank, max_goal_speed=0.2)
        assert c._uses_kernel()
        c.set_goal(c.goal_position + [0.05, 0.0, 0.0])
        c.update(q, qd, DT)
        return c

    cost = one_step(es.EnergyTank(1.0, 1.0)).last_update.goal_cost  # the full step's exact price
    assert 1e-6 < cost < 1.0
    c = one_step(es.EnergyTank(1.0, cost - over))
    info = c.last_update
    assert info.goal_fraction == 1.0 and info.goal_cost == cost  # paid in full (within the allowance)
    assert info.credited == 0.0 and c.tank.energy == info.tank_energy == 0.0
