"""ESPolicy.from_impedance: the classical spring-damper u = -K x - D v as an ES policy.

Exactness of the law at random states, certification, the step response of the critically
damped spring-damper on YuMi and Panda in MuJoCo at 1 kHz, the CLI's policy file, bad input.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.impedance import (damping_for_ratio, joint_damping_at_tool, rotational_stiffness_for,
                                           translational_inertia)
from es_impedance.exceptions import InvalidInputError

K = 500.0
STEP = 0.03  # m, the goal step
SETTLE_BAND = 0.02  # the 2 % settling band
#: the settling time may differ from the named spring-damper's by this fraction
SETTLING_TOLERANCE = 0.05
#: the largest overshoot accepted, a fraction of the step: the critically damped response has
#: none, and 5 % of zero is no tolerance; an overshoot inside the 2 % settling band is
#: invisible to the settling criterion, so the band is the bound (measured: <= 1.1 %)
OVERSHOOT_TOLERANCE = SETTLE_BAND


def random_states(n=200, seed=0):
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-6, 1, size=(n, 1))
    return rng.normal(size=(n, 3)) * scale, rng.normal(size=(n, 3)) * scale * 3


def assert_law(pi, Kv, Dv, seed=0):
    x, v = random_states(seed=seed)
    ref = -Kv * x - Dv * v
    for u in (pi.action(x, v), pi.action_reference(x, v), np.array([pi.action(a, b) for a, b in zip(x, v)])):
        err = np.abs(u - ref) / np.maximum(np.abs(ref), 1e-300)
        assert err.max() <= 1e-12, err.max()


@pytest.mark.parametrize("kwargs, Kv, Dv", [
    (dict(stiffness=500.0, damping=80.0), [500.0] * 3, [80.0] * 3),
    (dict(stiffness=[300.0, 500.0, 800.0], damping=[40.0, 60.0, 90.0], seed=3), [300, 500, 800], [40, 60, 90]),
    (dict(stiffness=[300.0, 500.0, 800.0], damping_ratio=[1.0, 0.7, 1.2], mass=[2.0, 3.0, 4.0]),
     [300, 500, 800], [2 * 1.0 * math.sqrt(600), 2 * 0.7 * math.sqrt(1500), 2 * 1.2 * math.sqrt(3200)]),
    (dict(stiffness=500.0, damping_ratio=1.0, mass=4.0, icnn_hidden=(24, 24), damping_hidden=(12, 12)),
     [500.0] * 3, [2 * math.sqrt(2000.0)] * 3),
])
def test_action_is_the_spring_damper_exactly(kwargs, Kv, Dv):
    pi = es.ESPolicy.from_impedance(**kwargs)
    Kv, Dv = np.asarray(Kv, float), np.asarray(Dv, float)
    assert np.array_equal(pi.stiffness, Kv)
    assert_law(pi, Kv, Dv)
    x, v = random_states(20, seed=1)
    assert np.abs(pi.potential_net.grad(x)).max() == 0.0  # grad Psi = 0 everywhere
    assert np.allclose(pi.damping(v), np.diag(Dv), rtol=1e-13, atol=0)  # D(v) = D for every v
    assert np.allclose(pi.potential(x), 0.5 * (Kv * x * x).sum(-1), rtol=1e-13, atol=0)


def test_policy_is_learnable_and_stays_a_valid_es_policy():
    """The clamp leaves room around K, the zero output layers move when perturbed."""
    pi = es.ESPolicy.from_impedance(500.0, damping=80.0)
    lo, hi = pi.eta_bounds
    assert lo < 500.0 < hi
    theta = pi.get_params() + 0.3 * np.random.default_rng(0).normal(size=pi.num_params)
    pi.set_params(theta)
    x, v = random_states(50)
    assert np.abs(pi.action(x, v) - (-500.0 * x - 80.0 * v)).max() > 1e-3  # the law has moved
    assert np.linalg.eigvalsh(pi.damping(v)).min() >= pi.damping_net.d_min
    assert np.all(np.linalg.eigvalsh(pi.potential_hessian(x)) >= pi.stiffness.min() - 1e-9)


def test_certified_proved():
    verify = pytest.importorskip("verify")
    robot = es.load_robot("yumi_right")
    pi = es.ESPolicy.from_impedance(K, damping=damping_for_ratio(robot, K, 1.0))
    cert = verify.certify(pi)  # the default budget (about 4 s)
    assert cert.ok and cert.proved, {n: (c.passed, c.evidence) for n, c in cert.checks.items()}


def test_damping_ratio_uses_the_named_mass():
    """D = 2 zeta sqrt(K m): a damping-ratio formula off by any factor fails here."""
    pi = es.ESPolicy.from_impedance(400.0, damping_ratio=0.5, mass=2.5)
    assert np.allclose(np.diag(pi.damping(np.zeros(3))), 2 * 0.5 * math.sqrt(400.0 * 2.5), rtol=1e-13)


def test_damping_for_ratio_is_critical_with_the_cartesian_inertia():
    robot = es.load_robot("panda")
    q = robot.q_home
    J = robot.jacobian(q)
    Lam = np.linalg.inv(J @ np.linalg.solve(robot.mass_matrix(q), J.T))
    assert np.allclose(translational_inertia(robot), Lam[:3, :3], rtol=1e-10)
    D = damping_for_ratio(robot, K, 1.0)
    assert np.allclose(D, 2 * np.sqrt(K * np.diag(Lam)[:3]), rtol=1e-12)
    B = np.full(robot.nq, 0.5)
    Jbar = np.linalg.solve(robot.mass_matrix(q), J.T) @ Lam
    assert np.allclose(joint_damping_at_tool(robot, B), (Jbar.T @ np.diag(B) @ Jbar)[:3, :3], rtol=1e-10)
    assert np.allclose(damping_for_ratio(robot, K, 1.0, joint_damping=B),
                       D - np.diag(joint_damping_at_tool(robot, B)), rtol=1e-12)


def test_a_full_damping_matrix_is_the_law_exactly_and_learnable():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, 3))
    D = A @ A.T + 30.0 * np.eye(3)
    pi = es.ESPolicy.from_impedance([300.0, 500.0, 800.0], damping=D)
    x, v = random_states()
    ref = -np.array([300.0, 500.0, 800.0]) * x - v @ D.T
    for u in (pi.action(x, v), pi.action_reference(x, v)):
        assert (np.abs(u - ref) / np.maximum(np.abs(ref), 1e-300)).max() <= 1e-12
    assert np.allclose(pi.damping(v[:5]), D, rtol=1e-13, atol=1e-12)
    assert pi.damping_net.d_min == pytest.approx(np.linalg.eigvalsh(D).min() - pi.damping_net.eps ** 2, rel=1e-12)
    theta = pi.get_params() + 0.3 * rng.normal(size=pi.num_params)
    pi.set_params(theta)
    assert np.linalg.eigvalsh(pi.damping(v[:20])).min() >= pi.damping_net.d_min


def test_modal_damping_makes_every_mode_critical():
    """Phi^T D Phi = diag(2 zeta w_j) for the modes of (Lambda, K); a diagonal Lambda gives
    the per-axis 2 zeta sqrt(k m). Fails for a damping that is critical per axis only."""
    from es_impedance.policy.impedance import modal_damping
    import scipy.linalg

    robot = es.load_robot("panda")
    lam = translational_inertia(robot)
    Kv = np.array([300.0, 500.0, 800.0])
    w2, phi = scipy.linalg.eigh(np.diag(Kv), lam)
    for zeta in (0.7, 1.0):
        D = modal_damping(Kv, zeta, lam)
        assert np.allclose(phi.T @ D @ phi, np.diag(2 * zeta * np.sqrt(w2)), rtol=1e-10, atol=1e-9)
        pi = es.ESPolicy.from_impedance(Kv, damping_ratio=zeta, mass=lam)
        assert np.allclose(pi.damping(np.zeros(3)), D, rtol=1e-12, atol=1e-10)
    per_axis = np.diag(np.diag(lam))
    assert np.allclose(modal_damping(Kv, 1.0, per_axis), np.diag(2 * np.sqrt(Kv * np.diag(lam))), rtol=1e-12)
    diag_design = np.diag(damping_for_ratio(robot, Kv, 1.0))
    off = phi.T @ diag_design @ phi
    assert np.abs(off - np.diag(np.diag(off))).max() > 1.0  # per-axis damping couples Panda's modes


def test_coupled_damping_for_ratio_subtracts_the_joint_damping():
    from es_impedance.policy.impedance import modal_damping

    robot = es.load_robot("panda")
    B = np.full(robot.nq, 0.5)
    D = damping_for_ratio(robot, K, 1.0, joint_damping=B, coupled=True)
    D_B = joint_damping_at_tool(robot, B)
    assert D.shape == (3, 3) and np.allclose(D, D.T)
    assert np.allclose(D + 0.5 * (D_B + D_B.T), modal_damping(np.full(3, K), 1.0, translational_inertia(robot)),
                       rtol=1e-12)
    k_rot = rotational_stiffness_for(robot, K, separation=2.0)
    assert k_rot == pytest.approx(rotational_stiffness_for(robot, K) * 4.0 / 9.0, rel=1e-12)


@pytest.mark.parametrize("call, argument", [
    (lambda r: es.ESPolicy.from_impedance(K, damping=[[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "damping"),
    (lambda r: es.ESPolicy.from_impedance(K, damping=-np.eye(3)), "damping"),
    (lambda r: es.ESPolicy.from_impedance(K, damping=np.eye(2)), "damping"),
    (lambda r: es.ESPolicy.from_impedance(K, damping=np.full((3, 3), np.nan)), "damping"),
    (lambda r: es.ESPolicy.from_impedance(K, damping_ratio=1.0, mass=np.diag([1.0, -1.0, 1.0])), "mass"),
    (lambda r: es.ESPolicy.from_impedance(K, damping_ratio=[1.0, 0.5, 1.0], mass=np.eye(3)), "damping_ratio"),
    (lambda r: damping_for_ratio(r, K, [1.0, 0.5, 1.0], coupled=True), "damping_ratio"),
    (lambda r: damping_for_ratio(r, K, 1.0, coupled="yes"), "coupled"),
    (lambda r: damping_for_ratio(r, K, 1.0, joint_damping=1e4, coupled=True), "joint_damping"),
    (lambda r: rotational_stiffness_for(r, K, separation=0.0), "separation"),
    (lambda r: rotational_stiffness_for(r, K, separation=True), "separation"),
])
def test_bad_matrices_and_options_are_named(call, argument):
    robot = es.load_robot("panda")
    with pytest.raises(InvalidInputError, match=re.escape(argument)):
        call(robot)


def test_coupled_policy_is_certified_proved():
    verify = pytest.importorskip("verify")
    robot = es.load_robot("panda")
    pi = es.ESPolicy.from_impedance(K, damping=damping_for_ratio(robot, K, 1.0, coupled=True))
    cert = verify.certify(pi)
    assert cert.ok and cert.proved, {n: (c.passed, c.evidence) for n, c in cert.checks.items()}


# ---------------------------------------------------------------------------- step response
def critically_damped_error(t, K, m):
    """e(t) / e(0) of m x'' + 2 sqrt(K m) x' + K x = 0 from rest: (1 + w t) exp(-w t)."""
    w = math.sqrt(K / m)
    return (1.0 + w * t) * np.exp(-w * t)


def settling_time(t, e, band=SETTLE_BAND):
    """The first time after which |e| stays within ``band`` (e normalised to e(0) = 1)."""
    outside = np.nonzero(np.abs(e) > band)[0]
    if len(outside) == 0:
        return 0.0
    if outside[-1] + 1 >= len(t):
        return math.inf
    return float(t[outside[-1] + 1])


def step_response(name, axis, compensate=True, duration=None, coupled=False, rot_stiffness=None):
    """(overshoot, measured and analytic 2 % settling times, m) of a STEP goal step along
    ``axis`` from rest at home: the policy critically damped with the arm's translational
    Cartesian inertia at home (``coupled``: the modal damping of the full Lambda_p, else
    per axis), less the Cartesian damping of the controller's D_q and the model's passive
    joint damping when ``compensate``; the controller's rotational stiffness
    ``rot_stiffness`` (default the controller's). The analytic response is the critically
    damped m x'' + 2 sqrt(K m) x' + K x = 0 with m = Lambda_ii."""
    from es_impedance.closedloop.simulate import simulate

    robot = es.load_robot(name)
    m = float(np.diag(translational_inertia(robot))[axis])
    passive = np.asarray(robot.mj_model.dof_damping, dtype=float)
    assert passive.shape == (robot.nq,)  # the arm's own dofs only (built-in models)
    rot = {} if rot_stiffness is None else {"rot_stiffness": rot_stiffness}
    probe = es.CartesianESController(robot, es.ESPolicy.from_impedance(K, damping=1.0), **rot)
    B = probe.joint_damping + passive if compensate else None
    pi = es.ESPolicy.from_impedance(K, damping=damping_for_ratio(robot, K, 1.0, joint_damping=B, coupled=coupled))
    p0, R0 = robot.forward_kinematics(robot.q_home)
    goal = p0 + STEP * np.eye(3)[axis]
    ctrl = es.CartesianESController(robot, pi, goal=(goal, R0), **rot)
    t_an = 5.84 * math.sqrt(m / K)  # (1 + w t) e^{-w t} = 0.02 at w t = 5.834
    tr = simulate(ctrl, robot.q_home, duration=duration or round(2 * t_an + 0.2, 1), rate=1000.0,
                  error_estimate=None)
    e = (tr.tool_position - goal)[:, axis] / -STEP
    overshoot = max(0.0, -float(e.min()))
    return overshoot, settling_time(tr.times, e), settling_time(tr.times, critically_damped_error(tr.times, K, m)), m


CASES = [("yumi_right", 0), ("yumi_right", 1), ("yumi_right", 2), ("panda", 0), ("panda", 1)]


@pytest.mark.slow
@pytest.mark.parametrize("name, axis", CASES)
def test_step_response_is_the_critically_damped_spring_damper(name, axis):
    overshoot, ts, ts_an, m = step_response(name, axis)
    assert overshoot <= OVERSHOOT_TOLERANCE, overshoot
    assert abs(ts / ts_an - 1.0) <= SETTLING_TOLERANCE, (ts, ts_an, m)


@pytest.mark.slow
@pytest.mark.slow
@pytest.mark.parametrize("name", ["yumi_right", "panda"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_coupled_damping_with_the_rotation_held_is_critical_on_every_axis(name, axis):
    """The modal damping of the full Lambda_p (damping_for_ratio(..., coupled=True)) with the
    rotation held by rotational_stiffness_for (separation 3): the step along every axis of
    both arms is the critically damped spring-damper of mass Lambda_ii to 5 % (measured:
    settling within 1.5 % on Panda, 4.0 % on YuMi; overshoot <= 0.01 %)."""
    robot = es.load_robot(name)
    k_rot = rotational_stiffness_for(robot, K)
    overshoot, ts, ts_an, m = step_response(name, axis, coupled=True, rot_stiffness=k_rot)
    assert overshoot <= OVERSHOOT_TOLERANCE, overshoot
    assert abs(ts / ts_an - 1.0) <= SETTLING_TOLERANCE, (ts, ts_an, m, k_rot)


@pytest.mark.slow
def test_panda_z_step_with_the_soft_rotation_is_late():
    """With the authors' k_rot = 4 N m/rad Panda's rotational modes sit near its z mode:
    the tool pitches during the z step and it settles about 9 % late, whichever
    translational damping. This pins why the coupled test holds the rotation (and that the
    5 % comparison can fail)."""
    for coupled in (False, True):
        overshoot, ts, ts_an, m = step_response("panda", 2, coupled=coupled)
        assert ts / ts_an > 1.05, (coupled, ts, ts_an)


@pytest.mark.slow
def test_step_response_without_the_joint_damping_is_slow_on_yumi():
    """YuMi's MJCF has passive joint damping (about 1 N m s/rad on the first joints): left
    uncompensated the step is overdamped and settles > 15 % late. This pins that the
    compensation matters (and that the settling comparison can fail)."""
    overshoot, ts, ts_an, m = step_response("yumi_right", 0, compensate=False)
    assert ts / ts_an > 1.15


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, argument", [
    (dict(stiffness=0.0, damping=1.0), "stiffness"),
    (dict(stiffness=-5.0, damping=1.0), "stiffness"),
    (dict(stiffness=float("nan"), damping=1.0), "stiffness"),
    (dict(stiffness=True, damping=1.0), "stiffness"),
    (dict(stiffness="500", damping=1.0), "stiffness"),
    (dict(stiffness=[1.0, 2.0], damping=1.0), "stiffness"),
    (dict(stiffness=[[1.0, 2.0, 3.0]], damping=1.0), "stiffness"),
    (dict(stiffness=500.0), "damping_ratio, damping"),
    (dict(stiffness=500.0, damping=1.0, damping_ratio=1.0), "damping_ratio, damping"),
    (dict(stiffness=500.0, damping=float("inf")), "damping"),
    (dict(stiffness=500.0, damping=[1.0, -1.0, 1.0]), "damping"),
    (dict(stiffness=500.0, damping=1e-7), "damping"),
    (dict(stiffness=500.0, damping=1.0, mass=2.0), "mass"),
    (dict(stiffness=500.0, damping_ratio=1.0), "mass"),
    (dict(stiffness=500.0, damping_ratio=1.0, mass=0.0), "mass"),
    (dict(stiffness=500.0, damping_ratio=-1.0, mass=1.0), "damping_ratio"),
    (dict(stiffness=500.0, damping_ratio=[1.0, 1.0], mass=1.0), "damping_ratio"),
    (dict(stiffness=500.0, damping=1.0, dim=0), "dim"),
    (dict(stiffness=500.0, damping=1.0, dim=True), "dim"),
    (dict(stiffness=500.0, damping=1.0, stiffness_bounds=(600.0, 1000.0)), "stiffness_bounds"),
    (dict(stiffness=500.0, damping=1.0, stiffness_bounds=(10.0,)), "stiffness_bounds"),
    (dict(stiffness=500.0, damping=1.0, d_min=2.0), "d_min"),
    (dict(stiffness=500.0, damping=1.0, d_min=0.0), "d_min"),
    (dict(stiffness=500.0, damping=1.0, eps=0.0), "eps"),
    (dict(stiffness=500.0, damping=1.0, icnn_hidden=(0,)), "icnn_hidden"),
])
def test_bad_arguments_are_named(kwargs, argument):
    with pytest.raises(InvalidInputError, match=f"^{re.escape(argument)}[:[]"):
        es.ESPolicy.from_impedance(**kwargs)


def test_damping_for_ratio_refuses_bad_input():
    robot = es.load_robot("panda")
    with pytest.raises(InvalidInputError, match="^robot:"):
        damping_for_ratio("panda", K, 1.0)
    with pytest.raises(InvalidInputError, match="^damping_ratio:"):
        damping_for_ratio(robot, K, 0.0)
    with pytest.raises(InvalidInputError, match="^joint_damping:"):
        damping_for_ratio(robot, K, 1.0, joint_damping=-1.0)
    with pytest.raises(InvalidInputError, match="^joint_damping:"):
        damping_for_ratio(robot, K, 1.0, joint_damping=1e4)  # more than the critical damping alone


def test_d_min_given_keeps_the_law():
    pi = es.ESPolicy.from_impedance([300.0, 400.0, 500.0], damping=[30.0, 50.0, 70.0], d_min=5.0)
    assert pi.damping_net.d_min == 5.0
    assert_law(pi, np.array([300.0, 400.0, 500.0]), np.array([30.0, 50.0, 70.0]))


# ---------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("cli, kwargs", [
    (["--stiffness", "500", "--damping-ratio", "1", "--robot", "panda"], None),
    (["--stiffness", "500", "--damping-ratio", "1", "--robot", "panda", "--coupled"], "coupled"),
    (["--stiffness", "300", "400", "500", "--damping-ratio", "0.8", "--mass", "2", "3", "4", "--seed", "2"],
     dict(stiffness=[300.0, 400.0, 500.0], damping_ratio=0.8, mass=[2.0, 3.0, 4.0], seed=2)),
    (["--stiffness", "500", "--damping-coefficient", "80", "--icnn", "24", "24", "--damping", "12", "12"],
     dict(stiffness=500.0, damping=80.0, icnn_hidden=(24, 24), damping_hidden=(12, 12))),
])
def test_cli_new_writes_the_classmethods_policy(tmp_path, cli, kwargs, capsys):
    from es_impedance.cli import main

    out = tmp_path / "p.safetensors"
    assert main(["new", "--dim", "3", *cli, "--out", str(out)]) == 0
    loaded = es.load_policy(out)
    if kwargs in (None, "coupled"):
        kwargs = dict(stiffness=500.0, damping=damping_for_ratio(es.load_robot("panda"), K, 1.0,
                                                                 coupled=kwargs == "coupled"))
    expected = es.ESPolicy.from_impedance(**kwargs)
    assert np.array_equal(loaded.get_params(), expected.get_params())
    assert loaded.config() == expected.config()
    x, v = random_states(50)
    assert np.array_equal(loaded.action(x, v), expected.action(x, v))
    printed = capsys.readouterr().out
    assert "u = -K x - D v" in printed
    if "--robot" in cli:
        k_rot = rotational_stiffness_for(es.load_robot("panda"), K)
        assert f"rot_stiffness >= {k_rot:.4g} N m/rad" in printed


def test_cli_new_without_damping_options_is_unchanged(tmp_path):
    from es_impedance.cli import main

    out = tmp_path / "p.safetensors"
    assert main(["new", "--dim", "3", "--stiffness", "2", "--out", str(out)]) == 0
    expected = es.ESPolicy(3, eta_init=2.0, eta_bounds=(1e-3, 5.0), d_min=1e-3)
    assert np.array_equal(es.load_policy(out).get_params(), expected.get_params())


@pytest.mark.parametrize("cli, message", [
    (["--stiffness", "500", "--damping-ratio", "1"], "--mass, --robot"),
    (["--stiffness", "500", "--damping-ratio", "1", "--mass", "2", "--robot", "panda"], "--mass, --robot"),
    (["--stiffness", "500", "--damping-ratio", "1", "--damping-coefficient", "3"], "--damping-ratio, --damping-coeff"),
    (["--damping-ratio", "1", "--mass", "2"], "--stiffness"),
    (["--stiffness", "500", "--damping-coefficient", "80", "--mass", "2"], "--mass/--robot"),
    (["--stiffness", "500", "--mass", "2"], "--mass/--robot"),
    (["--stiffness", "500", "--damping-coefficient", "80", "-1", "2"], "damping"),
    (["--stiffness", "500", "--damping-coefficient", "80", "80"], "--damping-coefficient"),
    (["--stiffness", "500", "--damping-ratio", "1", "--robot", "no_such_arm"], "no_such_arm"),
    (["--stiffness", "500", "--damping-ratio", "1", "--mass", "2", "--coupled"], "--coupled"),
    (["--stiffness", "500", "--damping-coefficient", "80", "--coupled"], "--coupled"),
])
def test_cli_new_refuses_bad_options(tmp_path, cli, message, capsys):
    from es_impedance.cli import main

    out = tmp_path / "p.safetensors"
    assert main(["new", "--dim", "3", *cli, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
