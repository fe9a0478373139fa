"""verify/checks_tank.py: the tank ledger holds for pumping, steps and circles with random
stiffness schedules and passive environments; a tank refilled from outside fails it; an
unpaid moving goal (no tank) is outside the guarantee (not applicable) and its energy grows
without bound under pumping; all three not applicable when set_goal jumps."""

import math

import numpy as np
import pytest

import broken_controllers as bc
import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.closedloop.tracking import natural_frequency, simulate_tracking
from verify.checks_tank import TANK_CHECK_NAMES, run_tank_checks
from verify.controller import certify_controller
from verify.controller_base import check_result as _result


@pytest.fixture(scope="module")
def robot():
    return es.load_robot("yumi_right")


def test_tank_checks_pass_with_the_tank(robot):
    c = bc.correct_with_tank(robot)
    before = (c.goal_position.copy(), c.tank.energy)
    out = run_tank_checks(c, rate=1000.0, seed=2, runs=3, duration=0.8, result=_result)
    assert set(out) == set(TANK_CHECK_NAMES)
    for name, r in out.items():
        assert r.passed, (name, r.message)
        # a check passes exactly when its margin is >= 0: the certificate reader judges so
        assert r.margin >= 0.0, (name, r.margin)
    kinds = [run["goal"]["kind"] for run in out["tank_ledger"].details["runs"]]
    assert kinds == ["pumping", "steps", "circle"]
    assert out["tank_ledger"].details["runs"][1]["stiffness"] is not None  # a stiffness schedule ran
    assert np.array_equal(c.goal_position, before[0]) and c.tank.energy == before[1]  # never changed


def test_a_tank_refilled_from_outside_fails_the_pumping_ledger(robot):
    c = bc.tank_refilled_from_outside(robot)
    out = run_tank_checks(c, rate=1000.0, seed=2, runs=1, duration=0.8, result=_result)
    led = out["tank_ledger"]
    assert not led.passed and led.margin < 0 and led.counterexample["goal"]["kind"] == "pumping", led.message
    assert out["goal_speed_limit"].passed and out["tank_nonnegative"].passed  # not the point


def test_unpaid_moving_goal_is_outside_the_guarantee_and_grows_without_bound(robot):
    """Without a tank (the default controller: speed-limited goals) the tank checks say not
    applicable, the speed limit is checked; the energy an unpaid moving goal feeds in grows
    without bound (why the guarantee needs the tank), and through the tank it is bounded."""
    c = bc.moving_goal_without_tank(robot)
    out = run_tank_checks(c, rate=1000.0, seed=2, runs=1, duration=0.8, result=_result)
    for name in ("tank_ledger", "tank_nonnegative"):
        assert out[name].passed and out[name].details["applicable"] is False and "no tank" in out[name].message
    assert out["goal_speed_limit"].passed and out["goal_speed_limit"].details.get("applicable", True) is not False
    # pumping at the natural frequency: the energy gain keeps growing with time
    p0 = c.goal_position.copy()
    e = np.array([0.0, 1.0, 0.0])
    fn = natural_frequency(c, e)
    goal = lambda t: p0 + 0.03 * np.sin(2 * np.pi * fn * t) * e  # noqa: E731
    runs = [simulate_tracking(c, robot.q_home, goal, duration=d, error_estimate=None) for d in (1.0, 3.0)]
    assert runs[0].energy_gain > 0.02  # H itself rises above H(0) ...
    fed = [float(r.residual[-1]) for r in runs]  # ... and the energy fed in (H - H(0) + dissipated) keeps growing
    assert fed[0] > 0.02 and fed[1] > 2.0 * fed[0]
    # the same schedule through the tank: bounded by H(0) (the tank pays, then the goal waits)
    t = bc.correct_with_tank(robot)
    run = simulate_tracking(t, robot.q_home, goal, duration=3.0)
    assert run.ledger_holds and run.min_tank_energy >= 0.0
    # passive with the tank's storage: H(t) + (1 - f) dissipated(t) <= H(0) (+ integration error)
    f = t.tank.fill_fraction
    assert np.max(run.ledger + (1 - f) * run.dissipated - run.ledger[0]) <= run.error_estimate + 1e-9


def test_not_applicable_when_set_goal_jumps(robot):
    c = CartesianESController(robot, bc.reasonable_policy(), max_goal_speed=math.inf, max_goal_angular_speed=math.inf,
                              max_stiffness_rate=math.inf)
    assert not c.moves_gradually
    out = run_tank_checks(c, result=_result)
    assert all(r.passed and r.details["applicable"] is False for r in out.values())


def test_certify_controller_reports_the_tank_checks(robot):
    c = bc.correct_with_tank(robot)
    cert = certify_controller(c, checks=list(TANK_CHECK_NAMES), runs=2, duration=0.5)
    assert cert.ok and set(cert.checks) == set(TANK_CHECK_NAMES)
    assert "tank_ledger" in cert.to_dict()["checks"]
