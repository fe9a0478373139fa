"""Closed-loop MuJoCo simulation and its energy ledger; passive environments."""

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings

import broken_controllers as bc
import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.closedloop.passive import Obstacle, Payload, ToolEnvironment, ToolSpring, Wall, build_scene
from es_impedance.closedloop.random_environments import (
    random_environment,
    tool_environments,
    tool_geometry_center,
)
from es_impedance.exceptions import InvalidInputError, NonFiniteOutputError
from es_impedance.closedloop.simulate import default_timestep, simulate


@pytest.fixture(scope="module")
def robot():
    return es.load_robot("yumi_right")


@pytest.fixture(scope="module")
def ctrl(robot):
    return bc.correct_plain(robot)


@pytest.fixture(scope="module")
def q_start(robot):
    p, R = robot.forward_kinematics(robot.q_home)
    return robot.ik(p + np.array([0.06, 0.04, -0.04]), R)


@pytest.fixture(scope="module")
def free_run(ctrl, q_start):
    return simulate(ctrl, q_start, duration=0.8)


# ---------------------------------------------------------------------- timestep
@pytest.mark.parametrize("rate", [1000.0, 250.0, 300.0, 37.0])
def test_default_timestep_divides_the_control_period(rate):
    dt = default_timestep(rate)
    ratio = (1.0 / rate) / dt
    n = round(ratio)
    assert dt <= 5e-4 * (1 + 1e-12)
    assert abs(ratio - n) < 1e-9  # a divisor of the period ...
    assert n == 1 or (1.0 / rate) / (n - 1) > 5e-4  # ... and the largest one not above 0.5 ms


def test_zero_order_hold(ctrl, q_start):
    tr = simulate(ctrl, q_start, duration=0.048, rate=250.0, error_estimate=None)
    assert tr.substeps == 8 and tr.timestep == pytest.approx(5e-4)
    assert ctrl.robot.mj_model.opt.timestep == 0.001  # the robot's own model is not modified
    tau = tr.tau[:-1].reshape(-1, 8, 7)
    assert np.all(tau == tau[:, :1])  # held within each 4 ms period
    assert np.any(np.abs(np.diff(tau[:, 0], axis=0)) > 0)  # and updated between periods
    for k in range(0, len(tr.times) - 1, 8):
        assert np.allclose(tr.tau[k], ctrl.torque(tr.q[k], tr.qdot[k]), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- ledger identity
def test_free_motion_ledger_identity_is_small_and_first_order(ctrl, q_start, free_run):
    tr = free_run
    H0 = tr.ledger[0]
    assert tr.ledger_holds and tr.energy_gain <= tr.error_estimate + 1e-12
    assert tr.dissipated[-1] > 0.5 * H0  # it converges and the ledger sees the dissipation
    # the energy the ledger cannot attribute is the integrator's error: small ...
    unacc = np.abs(tr.unaccounted).max()
    assert unacc <= 2e-3 * H0
    assert np.all(tr.constraint_work == 0) and tr.contact_steps == 0
    # ... and it converges at first order in the physics timestep (same control rate)
    fine = simulate(ctrl, q_start, duration=0.8, timestep=tr.timestep / 2, error_estimate=None)
    ratio = np.abs(fine.unaccounted).max() / unacc
    assert 0.3 < ratio < 0.7
    # the sampling work at 1 kHz is tiny compared with the dissipation
    assert abs(tr.sampling_work[-1]) <= 1e-3 * tr.dissipated[-1]
    # halving estimate recorded
    assert tr.error_method == "halving" and tr.halving_difference is not None
    assert tr.error_estimate == pytest.approx(2 * tr.halving_difference)


def test_ledger_terms_match_independent_computations(robot, ctrl, q_start):
    pl = Payload(0.4, np.array([0.01, -0.02, 0.05]))
    spring = ToolSpring(robot.forward_kinematics(robot.q_home)[0] + 0.02, 150.0, 3.0)
    tr = simulate(ctrl, q_start, duration=0.3, environment=[spring], payload=pl, error_estimate=None)
    scene = build_scene(robot, [spring], pl)
    d = mujoco.MjData(scene.mj_model)
    M = np.zeros((7, 7))
    for i in (0, len(tr.times) // 2, len(tr.times) - 1):
        q, v = tr.q[i], tr.qdot[i]
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(scene.mj_model, d)
        mujoco.mj_fullM(scene.mj_model, d, M)
        assert tr.kinetic_energy[i] == pytest.approx(0.5 * v @ M @ v, rel=1e-10, abs=1e-14)
        p, R = robot.forward_kinematics(q)
        com = p + R @ pl.offset
        assert tr.payload_energy[i] == pytest.approx(pl.mass * 9.81 * com[2], rel=1e-9)
        e = p - spring.anchor
        assert tr.environment_energy[i] == pytest.approx(0.5 * 150.0 * e @ e, rel=1e-9)
        assert tr.controller_potential[i] == pytest.approx(ctrl.potential_energy(q), rel=1e-10, abs=1e-13)
        H = tr.controller_potential[i] + tr.kinetic_energy[i] + tr.payload_energy[i] + tr.environment_energy[i]
        assert tr.ledger[i] == pytest.approx(H, rel=1e-12)
        # the controller's own storage uses the nominal model (no payload)
        assert tr.storage[i] == pytest.approx(ctrl.storage(q, v), rel=1e-9, abs=1e-12)
    assert tr.kinetic_energy[-1] != pytest.approx(tr.storage[-1] - tr.controller_potential[-1], rel=1e-6)


def test_payload_sags_and_its_potential_keeps_the_ledger(robot, ctrl):
    q0 = robot.q_home
    free = simulate(ctrl, q0, duration=1.0, error_estimate=None)
    loaded = simulate(ctrl, q0, duration=1.0, payload=Payload(0.5))
    drop = free.tool_position[-1, 2] - loaded.tool_position[-1, 2]
    assert drop > 1e-3  # the controller does not compensate the payload's weight
    assert loaded.payload_energy[-1] < loaded.payload_energy[0]
    assert loaded.ledger_holds
    # without U_payload the bookkeeping would be wrong by m g dz
    gap = loaded.payload_energy[0] - loaded.payload_energy[-1]
    assert gap > 10 * np.abs(loaded.unaccounted).max()


def test_wall_contact_energy_and_dissipation(robot, ctrl):
    p_home = robot.forward_kinematics(robot.q_home)[0]
    wall = Wall(p_home + np.array([0.0, 0.0, 0.01]), [0.0, 0.0, 1.0], 2000.0, 20.0)  # goal 1 cm inside
    tr = simulate(ctrl, robot.q_home, duration=0.5, environment=[wall])
    assert tr.environment_energy[0] == pytest.approx(0.5 * 2000.0 * 0.01**2)
    assert tr.tool_position[-1, 2] > p_home[2] + 1e-3  # pushed out of the wall
    assert tr.dissipated_environment[-1] > 0
    assert tr.ledger_holds


def test_rigid_obstacle_contact_is_passive(robot, ctrl, q_start):
    center = tool_geometry_center(robot, robot.q_home)
    ob = Obstacle("sphere", center + np.array([-0.05, -0.04, 0.0]), (0.03,))  # beside the goal, away from the start
    scene = build_scene(robot, [ob])
    d = mujoco.MjData(scene.mj_model)
    d.qpos[:] = q_start
    mujoco.mj_forward(scene.mj_model, d)
    assert scene.robot_contacts(d) == 0
    tr = simulate(ctrl, q_start, duration=0.8, environment=[ob])
    assert tr.contact_steps > 0
    assert tr.constraint_work[-1] < 0  # the contact took energy out
    assert tr.constraint_work.max() <= 1e-6
    assert tr.ledger_holds


# ---------------------------------------------------------------------- non-passive laws are flagged
def test_energy_injecting_controller_is_flagged(robot, q_start):
    tr = simulate(bc.energy_injecting(robot), q_start, duration=0.5, stop_on_energy_gain=5.0)
    assert not tr.ledger_holds and tr.worst_margin < -1.0
    assert tr.energy_gain > 1.0
    assert np.abs(tr.unaccounted).max() > 1.0  # the ledger cannot attribute the injected energy


def test_missing_gravity_breaks_the_ledger(robot, q_start):
    tr = simulate(bc.missing_gravity(robot), q_start, duration=0.5)
    assert not tr.ledger_holds
    assert tr.energy_gain > 0.5


# ---------------------------------------------------------------------- environments
def test_force_elements_are_gradients_and_dissipative():
    rng = np.random.default_rng(0)
    K = np.array([[200.0, 20.0, 0.0], [20.0, 100.0, 5.0], [0.0, 5.0, 50.0]])
    els = [ToolSpring([0.3, -0.2, 0.25], K, 0.0), Wall([0.3, -0.2, 0.25], [1.0, 1.0, 0.0], 1500.0, 0.0)]
    h = 1e-6
    for e in els:
        for _ in range(20):
            p = np.array([0.3, -0.2, 0.25]) + 0.03 * rng.standard_normal(3)
            grad = np.array([(e.energy(p + h * u) - e.energy(p - h * u)) / (2 * h) for u in np.eye(3)])
            assert np.allclose(e.force(p, np.zeros(3)), -grad, atol=1e-6)
            assert e.energy(p) >= 0
    wall = Wall([0, 0, 0], [0, 0, 1], 1000.0, 50.0)
    for _ in range(100):
        p = np.array([0, 0, -0.01]) + 0.005 * rng.standard_normal(3)
        v = rng.standard_normal(3)
        f = wall.force(p, v)
        assert f @ wall.normal >= 0  # pushes, never pulls
        # power into the tool = -dE/dt - dissipation, dissipation >= 0
        s = wall.penetration(p)
        dEdt = -1000.0 * s * (wall.normal @ v) if s > 0 else 0.0
        assert wall.dissipation(p, v) >= 0
        assert f @ v == pytest.approx(-dEdt - wall.dissipation(p, v), abs=1e-12)


def test_random_environment_is_seeded_and_starts_out_of_contact(robot, q_start):
    center = tool_geometry_center(robot, robot.q_home)
    a = random_environment(robot, 5, q0=q_start, obstacle_center=center, kinds=("obstacle",), max_elements=2)
    b = random_environment(robot, 5, q0=q_start, obstacle_center=center, kinds=("obstacle",), max_elements=2)
    assert a.describe() == b.describe()
    scene = build_scene(robot, a)
    d = mujoco.MjData(scene.mj_model)
    d.qpos[:] = q_start
    mujoco.mj_forward(scene.mj_model, d)
    assert scene.robot_contacts(d) == 0
    assert random_environment(robot, 6).describe() != a.describe()


@settings(max_examples=15)
@given(env=tool_environments(es.load_robot("yumi_right"), payload_probability=1.0, max_payload=0.5))
def test_drawn_environments_are_passive_and_within_rating(env):
    rng = np.random.default_rng(0)
    assert env.payload is not None and 0 < env.payload.mass <= 0.5
    for e in env.force_elements:
        for _ in range(5):
            p = np.array([0.38, -0.2, 0.25]) + 0.05 * rng.standard_normal(3)
            v = rng.standard_normal(3)
            assert e.energy(p) >= 0 and e.dissipation(p, v) >= -1e-12


# ---------------------------------------------------------------------- bad input and fail-safe
class NaNController(CartesianESController):
    calls = 0

    def torque(self, q, qdot):
        self.calls += 1
        tau = super().torque(q, qdot)
        return tau * np.nan if self.calls > 10 else tau


def test_non_finite_torque_stops_the_run(robot):
    c = NaNController(robot, bc.reasonable_policy())
    with pytest.raises(NonFiniteOutputError, match="non-finite"):
        simulate(c, robot.q_home, duration=0.1, error_estimate=None)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(rate=0.0), "rate"),
        (dict(rate=float("nan")), "rate"),
        (dict(duration=-1.0), "duration"),
        (dict(timestep=3e-4), "timestep"),
        (dict(integrator="rk4"), "integrator"),
        (dict(error_estimate="richardson"), "error_estimate"),
        (dict(environment="wall"), "environment"),
        (dict(environment=[1.0]), r"environment\[0\]"),
        (dict(payload=0.3), "payload"),
        (dict(qdot0=np.zeros(6)), "qdot0"),
    ],
)
def test_bad_arguments_name_the_argument(robot, ctrl, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        simulate(ctrl, robot.q_home, **kwargs)


def test_bad_q0_and_controller(robot, ctrl):
    with pytest.raises(InvalidInputError, match="q0"):
        simulate(ctrl, np.full(7, np.nan))
    with pytest.raises(InvalidInputError, match="controller"):
        simulate(object(), robot.q_home)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Payload(0.6), "rating"),
        (lambda: Payload(-0.1), "mass"),
        (lambda: ToolSpring([0, 0, 0], -1.0), "stiffness"),
        (lambda: ToolSpring([0, 0], 1.0), "anchor"),
        (lambda: Wall([0, 0, 0], [0, 0, 0]), "normal"),
        (lambda: Wall([0, 0, 0], [0, 0, 1], damping=-1.0), "damping"),
        (lambda: Obstacle("cone", [0, 0, 0], (0.1,)), "shape"),
        (lambda: Obstacle("box", [0, 0, 0], (0.1,)), "size"),
        (lambda: ToolEnvironment(("spring",)), r"environment\[0\]"),
    ],
)
def test_bad_environment_elements(make, match):
    with pytest.raises(InvalidInputError, match=match):
        make()


def test_random_environment_bad_input(robot):
    with pytest.raises(InvalidInputError, match="kinds"):
        random_environment(robot, 0, kinds=("lava",))
    with pytest.raises(InvalidInputError, match="max_payload"):
        random_environment(robot, 0, max_payload=1.0)
    assert math.isfinite(default_timestep(1000.0))
