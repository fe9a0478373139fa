"""verify.controller: each broken controller is flagged by the right check, correct
controllers pass, the pointwise power balance is exact, the rate scan finds where the
ledger breaks."""

import json
import math

import numpy as np
import pytest

import broken_controllers as bc
import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.exceptions import InvalidInputError
from verify.controller import (
    CONTROLLER_CHECK_NAMES,
    add_controller_section,
    certify_controller,
    check_discrete_time,
    check_pointwise_passivity,
    check_rotation_continuity,
    check_skew_symmetry,
    critical_rate_estimates,
    power_balance,
    scan_sample_rates,
)

# short runs: the checks' logic is the same as with the defaults, the budget is smaller
QUICK = dict(examples=12, runs=2, duration=0.6, convergence_duration=2.5, scan=False)


@pytest.fixture(scope="module")
def robot():
    return es.load_robot("yumi_right")


# ---------------------------------------------------------------------- power balance
def test_power_balance_identity_is_exact_for_the_documented_law(robot):
    rng = np.random.default_rng(1)
    for make in bc.CORRECT.values():
        c = make(robot)
        for _ in range(10):
            q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9)
            qdot = rng.standard_normal(7) * 10 ** rng.uniform(-3, 0)
            tau_ext = rng.standard_normal(7)
            b = power_balance(c, q, qdot, tau_ext)
            assert b["method"] == "analytic"
            assert abs(b["dVdt"] - b["predicted"]) <= 1e-9 * b["scale"]
            assert b["dVdt"] <= b["supply"] + 1e-9 * b["scale"]
            # analytic potential rate agrees with central differences of potential_energy
            assert abs(b["potential"] - b["potential_fd"]) <= 1e-6 * b["scale"] + b["fd_noise"]


def test_power_balance_sees_the_missing_gravity_work(robot):
    c = bc.missing_gravity(robot)
    q = robot.q_home
    g = robot.gravity(q)
    qdot = -1e-2 * g / np.linalg.norm(g)  # moving "downhill"
    b = power_balance(c, q, qdot, np.zeros(7))
    assert b["dVdt"] - b["predicted"] == pytest.approx(-qdot @ g, rel=1e-6)
    assert b["dVdt"] > 0  # energy appears from nowhere the storage function knows


def test_flip_fixture_is_consistent_with_its_own_potential(robot):
    c = bc.flip_rotation(robot)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(robot.lower * 0.8, robot.upper * 0.8)
        b = power_balance(c, q, 0.1 * rng.standard_normal(7), np.zeros(7))
        assert b["method"] == "finite_difference"
        assert abs(b["dVdt"] - b["predicted"]) <= 1e-6 * b["scale"] + b["fd_noise"]


# ---------------------------------------------------------------------- individual checks
def test_skew_symmetry_passes_on_the_model_and_fails_on_a_wrong_coriolis(robot):
    assert check_skew_symmetry(robot, samples=8).passed

    class HalfCoriolis:
        def __init__(self, r):
            self._r = r

        def __getattr__(self, name):
            return getattr(self._r, name)

        def coriolis_matrix(self, q, qdot):
            return 0.5 * self._r.coriolis_matrix(q, qdot)

    res = check_skew_symmetry(HalfCoriolis(robot), samples=4)
    assert not res.passed and res.counterexample is not None


def test_rotation_continuity_flags_only_the_flip_law(robot):
    good = check_rotation_continuity(bc.correct_plain(robot), samples=6)
    bad = check_rotation_continuity(bc.flip_rotation(robot), samples=6)
    assert good.passed and good.margin > 0
    assert not bad.passed
    # the hemisphere flip jumps by ~2 * (2 k_rot sin(pi/2)) |J_w^T n|: order k_rot, not k_rot * delta
    assert bad.counterexample["jump_over_k_rot"] > 0.1


def test_pointwise_check_finds_the_projected_posture_at_low_speed(robot):
    res = check_pointwise_passivity(bc.projected_posture(robot, stiffness=5.0), seed=3, examples=8)
    assert not res.passed and res.details["violations"] > 0
    ce = res.counterexample
    assert ce["dVdt_W"] > ce["supply_W"]


# ---------------------------------------------------------------------- fixtures flagged, correct pass
@pytest.mark.parametrize("name", sorted(bc.BROKEN))
def test_broken_controllers_are_flagged_by_the_named_checks(robot, name):
    c = bc.BROKEN[name](robot)
    cert = certify_controller(c, seed=0, **QUICK)
    assert not cert.ok
    for check in bc.FLAGGED_BY[name]:
        assert not cert.checks[check].passed, (name, check, cert.checks[check].message)
        assert cert.checks[check].margin < 0
        assert cert.checks[check].message.startswith("FAILED")
    if name == "missing_gravity":  # also seen behaviourally in closed loop
        assert not cert.checks["closed_loop_ledger"].passed
        assert not cert.checks["free_motion_convergence"].passed
    if name == "projected_posture":
        assert "BREAKS" in cert.checks["optional_terms"].details["terms"]["posture"]


@pytest.mark.parametrize("name", sorted(bc.CORRECT))
def test_correct_controllers_pass(robot, name):
    c = bc.CORRECT[name](robot)
    cert = certify_controller(c, seed=1, **QUICK)
    failed = {k: v.message for k, v in cert.checks.items() if not v.passed}
    assert cert.ok, failed
    assert set(cert.checks) == set(CONTROLLER_CHECK_NAMES)
    assert cert.checks["closed_loop_ledger"].details["largest_energy_gain_J"] <= (
        cert.checks["closed_loop_ledger"].details["largest_error_estimate_J"] + 1e-12)


def test_a_small_energy_gain_fails_the_closed_loop_ledger(robot):
    """A gravity model 25 % light gains about 0.1 J beyond the integrator's error estimate
    (well inside 0.01 .. 0.5 J, far below what the other broken fixtures gain): the ledger
    must fail it, and the same runs (seed, budget) pass with the correct gravity model.
    Fails when the ledger tolerates a gain of up to 1 J (or any fixed slack above 0.1 J)."""
    kw = dict(seed=3, checks=["closed_loop_ledger"], runs=2, duration=0.6)
    res = certify_controller(bc.light_gravity_model(robot), **kw).checks["closed_loop_ledger"]
    assert not res.passed and res.message.startswith("FAILED"), res.message
    assert -0.5 < res.margin < -0.01, res.margin  # a small gain beyond the error estimate
    assert res.details["largest_energy_gain_J"] < 0.5 + res.details["largest_error_estimate_J"]
    ok = certify_controller(bc.correct_plain(robot), **kw).checks["closed_loop_ledger"]
    assert ok.passed and ok.margin >= 0, ok.message


def test_torque_saturation_is_counted_and_can_break_passivity(robot):
    c = CartesianESController(robot, bc.reasonable_policy(), torque_limits=(-np.full(7, 0.5), np.full(7, 0.5)))
    cert = certify_controller(c, checks=["torque_saturation", "optional_terms"], examples=8, runs=1, duration=0.3)
    sat = cert.checks["torque_saturation"]
    assert sat.details["closed_loop_saturation_events"] > 0
    assert sat.details["pointwise_saturated_samples"] > 0
    assert not sat.passed  # 0.5 N m cannot hold the arm against gravity: the storage grows
    assert cert.checks["optional_terms"].passed  # configured, documented as conditional


# ---------------------------------------------------------------------- discrete time
def test_rate_scan_finds_the_breaking_rate_of_a_stiff_policy(robot):
    c = CartesianESController(robot, bc.stiff_policy())
    sc = scan_sample_rates(c, rate=250.0, min_rate=20.0)
    assert sc.breaking_rate is not None and sc.lowest_holding_rate is not None
    assert 20.0 <= sc.breaking_rate < sc.lowest_holding_rate <= 250.0
    for r, ok in zip(sc.rates, sc.holds):  # no rate above the breaking one breaks
        if r > sc.breaking_rate * (1 + 1e-12):
            assert ok, (r, sc.rates, sc.margins)
    assert sc.lowest_holding_rate / sc.breaking_rate <= 2 ** (1 / 16) * (1 + 1e-9)  # 3 bisections
    # Colgate-Schenkel with the certified stiffness is a sufficient rate: the ledger holds above it
    est = sc.estimates
    assert sc.breaking_rate <= est["colgate_rate_certified_hz"]
    assert est["stiffness_certified_N_per_m"] >= est["stiffness_sampled_N_per_m"]
    # the discrete-time check agrees with the scan on either side
    assert check_discrete_time(c, rate=sc.lowest_holding_rate, scan=False).passed
    assert not check_discrete_time(c, rate=sc.breaking_rate, scan=False).passed


def test_soft_policy_holds_at_the_egm_rate(robot):
    c = bc.correct_plain(robot)
    res = check_discrete_time(c, rate=250.0, scan=False)
    assert res.passed
    est = critical_rate_estimates(c)
    assert est["m_min_kg"] > 0 and est["damping_min_N_s_per_m"] > 0
    assert all(math.isfinite(v) for v in est.values())


# ---------------------------------------------------------------------- certificate
def test_certificate_serialises_and_verify_leaves_the_controller_alone(robot):
    pol = bc.reasonable_policy()
    c = CartesianESController(robot, pol, goal=robot.forward_kinematics(robot.q_home))
    theta, goal_p, goal_R, Dq = pol.get_params(), c.goal_position.copy(), c.goal_rotation.copy(), c.joint_damping.copy()
    cert = certify_controller(c, checks=["rotation_continuity", "gravity_compensation", "joint_damping",
                                         "optional_terms"])
    assert np.array_equal(pol.get_params(), theta)
    assert np.array_equal(c.goal_position, goal_p) and np.array_equal(c.goal_rotation, goal_R)
    assert np.array_equal(c.joint_damping, Dq) and c.posture is None
    data = json.loads(cert.to_json())
    assert data["ok"] is True and set(data["checks"]) == {"rotation_continuity", "gravity_compensation",
                                                          "joint_damping", "optional_terms"}
    assert data["bounds"]["stiffness_max"] >= data["bounds"]["stiffness_min"] > 0
    text = str(cert)
    assert "rotation_continuity" in text and "certified bounds" in text


def test_policy_is_wrapped_and_merged_into_a_report():
    report = {"ok": True, "checks": {}}
    cert = add_controller_section(report, bc.reasonable_policy(), robot="yumi_left",
                                  checks=["gravity_compensation", "joint_damping"])
    assert cert.robot == "yumi_left" and report["controller"]["robot"] == "yumi_left"
    assert report["ok"] is cert.ok is True


def test_bad_input(robot):
    c = bc.correct_plain(robot)
    with pytest.raises(InvalidInputError, match="rate"):
        certify_controller(c, rate=0.0)
    with pytest.raises(InvalidInputError, match="checks"):
        certify_controller(c, checks=["passivity_please"])
    with pytest.raises(InvalidInputError, match="policy"):
        certify_controller(es.ESPolicy(2, seed=0))
    with pytest.raises(InvalidInputError, match="robot"):
        certify_controller(c, robot="yumi_left")
    with pytest.raises(InvalidInputError, match="name"):
        certify_controller(bc.reasonable_policy(), robot="kuka_iiwa")
    with pytest.raises(InvalidInputError, match="seed"):
        certify_controller(c, seed=-1)
    with pytest.raises(InvalidInputError, match="runs"):
        certify_controller(c, runs=0)
    with pytest.raises(InvalidInputError, match="min_rate"):
        scan_sample_rates(c, rate=250.0, min_rate=0.0)
