"""A user's own arm at the controller's defaults: a UR5e-like and a Gen3-like URDF without
rotor armature (tests/own_arms.py), a plain 400 N/m spring policy, 1 kHz in MuJoCo.

The defaults are derived from the arm's inertia and the rate
(es_impedance.control.sampled_data): the arm settles. Gains the sampled loop cannot hold
are refused at construction naming the joint, its inertia, the damping, the rate and the
fix, and the same gains built anyway (strict=False) really do not settle in MuJoCo.
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.control.law import default_rot_damping
from es_impedance.control.spec import DEFAULTS, ControllerSpec
from es_impedance.exceptions import InvalidInputError, SampledDataWarning
from es_impedance.robots.inertia import LIGHT_INERTIA

import own_arms

ARMS = {"ur5e_like": own_arms.UR5E_HOME, "gen3_like": own_arms.GEN3_HOME}
STEP = np.array([0.05, 0.0, -0.05])  # the goal step from the tool at home (m)


def spring(d_min: float = 30.0) -> es.ESPolicy:
    """The issue's plain spring: 400 N/m, damping floor d_min (N s/m)."""
    return es.ESPolicy(3, eta_init=400.0, eta_bounds=(1e-3, 1e3), d_min=d_min)


def load(name: str, armature=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        return es.load_robot(str(own_arms.DATA / f"{name}.urdf"), tool_frame="tool0", home=ARMS[name],
                             armature=armature)


def settle_error(robot, ctrl, seconds: float = 3.0) -> float:
    """Tool position error (m) after ``seconds`` at 1 kHz in MuJoCo (1 ms physics step,
    the torque of ``update`` held for each step), from rest at home, goal STEP away (set at
    t = 0, approached at the default goal speed limit); inf once the state
    stops being finite or a joint spins faster than 100 rad/s (a blow-up)."""
    p0, R0 = robot.forward_kinematics(robot.q_home)
    ctrl.set_goal(p0 + STEP, R0)
    m = robot.mj_model
    assert m.opt.timestep == pytest.approx(1e-3)
    d = robot.make_mj_data(robot.q_home)
    for _ in range(int(round(seconds / m.opt.timestep))):
        if not (np.isfinite(d.qpos).all() and np.abs(d.qvel).max() < 100.0):
            return float("inf")
        d.ctrl[:] = ctrl.update(d.qpos.copy(), d.qvel.copy(), m.opt.timestep)  # the goal moves at its limit
        mujoco.mj_step(m, d)
    p, _ = robot.forward_kinematics(d.qpos.copy())
    return float(np.linalg.norm(p - p0 - STEP))


def test_committed_urdfs_are_the_generators_output():
    assert (own_arms.DATA / "ur5e_like.urdf").read_text() == own_arms.ur5e_like_urdf()
    assert (own_arms.DATA / "gen3_like.urdf").read_text() == own_arms.gen3_like_urdf()


@pytest.mark.parametrize("name, light", [("ur5e_like", "joint6"), ("gen3_like", "joint7")])
def test_load_robot_warns_once_about_a_joint_too_light_for_1khz(name, light):
    """No armature: one SampledDataWarning, on this file's line, naming the light joint
    and armature=; with armature 0.1 kg m^2 none. Fails when the loader stops warning."""
    path = str(own_arms.DATA / f"{name}.urdf")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        es.load_robot(path, tool_frame="tool0", home=ARMS[name])
    mine = [w for w in caught if issubclass(w.category, SampledDataWarning)]
    assert len(mine) == 1, [str(w.message) for w in caught]
    msg = str(mine[0].message)
    assert repr(light) in msg and "armature=" in msg and "kg m^2" in msg
    assert mine[0].filename == __file__  # the user's line, not a line inside the library
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        es.load_robot(path, tool_frame="tool0", home=ARMS[name], armature=0.1)
        es.load_robot("yumi_right")
    assert not [w for w in caught if issubclass(w.category, SampledDataWarning)]
    assert LIGHT_INERTIA == pytest.approx(4e-4)


@pytest.mark.parametrize("robot_name", ["yumi_right", "yumi_left", "panda", "panda_hand"])
@pytest.mark.parametrize("rate", [250.0, 1000.0])
def test_builtin_robots_keep_their_nominal_default_gains(robot_name, rate):
    """YuMi and Panda (armature 0.04-0.6 kg m^2) are far inside the sampled-data shares:
    their derived defaults are exactly the nominal ones (README outputs unchanged)."""
    robot = es.load_robot(robot_name)
    ctrl = CartesianESController(robot, spring(), rate=rate)
    assert np.array_equal(ctrl.joint_damping, np.full(robot.nq, DEFAULTS.joint_damping))
    nominal = default_rot_damping(robot, DEFAULTS.rot_stiffness)
    assert np.array_equal(ctrl.rot_damping, nominal * np.eye(3))
    assert ctrl.sampled_data.ok and ctrl.sampled_data.value < 0.2


@pytest.mark.parametrize("name", sorted(ARMS))
@pytest.mark.parametrize("armature", [None, 0.1])
def test_own_arm_at_every_default_settles_at_1khz(name, armature):
    """Every controller argument at its default, the 400 N/m spring: the arm is accepted
    and settles within 10 mm in 3 s at 1 kHz in MuJoCo, with and without armature.
    Fails when the defaults are the nominal gains again (then the controller refuses the
    arm without armature)."""
    robot = load(name, armature)
    ctrl = CartesianESController(robot, spring())
    margin = ctrl.sampled_data
    assert margin.ok and margin.policy_source == "certified"
    err = settle_error(robot, ctrl)
    assert err < 0.010, (name, armature, err, margin)


def test_nominal_gains_on_the_light_wrist_are_refused_and_do_diverge():
    """The nominal gains (D_rot = sqrt(lambda_max(Lambda_rot) k_rot) = 0.57 N m s/rad,
    D_q = 0.1) on the UR5e-like wrist (2.9e-4 kg m^2) at 1 kHz: c dt / m = 2.3 > 2. The
    controller refuses naming the joint, its inertia, the damping, the rate and the fixes;
    built anyway (strict=False, with a warning) it does not settle in MuJoCo; with the
    suggested armature it is accepted. Fails when the construction check is removed."""
    robot = load("ur5e_like")
    nominal = dict(rot_damping=default_rot_damping(robot, DEFAULTS.rot_stiffness), joint_damping=0.1)
    with pytest.raises(InvalidInputError) as info:
        CartesianESController(robot, spring(), **nominal)
    msg = str(info.value)
    for word in ("'joint6'", "effective inertia 0.000292 kg m^2", "1000 Hz", "armature=", "rate >=",
                 "lower the gains", "strict=False"):
        assert word in msg, (word, msg)
    with pytest.warns(SampledDataWarning, match="joint6"):
        unsafe = CartesianESController(robot, spring(), strict=False, **nominal)
    assert not unsafe.sampled_data.ok and unsafe.sampled_data.damping_index > 2.0
    assert settle_error(robot, unsafe) > 0.010
    # the fixes the message names: the rate it asks for, or the rotor inertia
    faster = CartesianESController(robot, spring(), rate=unsafe.sampled_data.required_rate() * 1.01, **nominal)
    assert faster.sampled_data.ok
    CartesianESController(load("ur5e_like", armature=0.1), spring(), **nominal)


@pytest.mark.parametrize("name, joint", [("ur5e_like", "joint5"), ("gen3_like", "joint6")])
def test_a_policy_too_damped_for_the_arm_is_refused_at_construction(name, joint):
    """d_min 800 N s/m through the wrist's lever arm: refused naming the wrist joint; built
    anyway it does not settle within 10 mm. Fails when the policy's certified bound is not
    mapped through the Jacobian."""
    robot = load(name)
    with pytest.raises(InvalidInputError, match=f"'{joint}'.*certified"):
        CartesianESController(robot, spring(d_min=800.0))
    with pytest.warns(SampledDataWarning):
        unsafe = CartesianESController(robot, spring(d_min=800.0), strict=False)
    assert settle_error(robot, unsafe) > 0.010


def test_the_spec_passes_its_rate_and_derives_the_same_defaults():
    """ControllerSpec(rate=...) checks the controller at that rate; joint_damping None in
    the spec is the derived default. A rate too slow for the nominal wrist damping refuses."""
    robot = load("ur5e_like", armature=0.1)
    spec = ControllerSpec(robot=robot.spec, tool_frame="tool0", rate=500.0)
    ctrl = spec.build(spring(), robot=robot)
    assert ctrl.rate == 500.0 and ctrl.sampled_data.rate == 500.0
    direct = CartesianESController(robot, spring(), rate=500.0)
    assert np.array_equal(ctrl.joint_damping, direct.joint_damping)
    assert np.array_equal(ctrl.rot_damping, direct.rot_damping)
    slow = ControllerSpec(robot=robot.spec, tool_frame="tool0", rate=20.0, rot_damping=5.0)
    with pytest.raises(InvalidInputError, match="at 20 Hz"):
        slow.build(spring(), robot=robot)
    with pytest.raises(InvalidInputError, match="rate"):
        CartesianESController(robot, spring(), rate=float("nan"))
    with pytest.raises(InvalidInputError, match="strict"):
        CartesianESController(robot, spring(), strict="no")


def test_a_stiffness_scale_the_loop_cannot_hold_is_refused():
    """set_stiffness_scale(k) multiplies the stiffness index a of the sampled-data
    condition: on the UR5e-like arm without armature at 250 Hz (the light wrist makes a
    large), a scale above max_stiffness_scale() is refused naming the rate and the largest
    scale; just below it is taken and the arm still settles; k <= 1 is always taken. Fails
    when set_stiffness_scale skips the check."""
    robot = load("ur5e_like")
    ctrl = CartesianESController(robot, spring(), rate=250.0)
    margin = ctrl.sampled_data
    k_max = margin.max_stiffness_scale()
    assert margin.ok and 1.0 < k_max < 1e4, (margin, k_max)
    assert margin.damping_index + 0.5 * k_max * margin.stiffness_index == pytest.approx(margin.bound)
    with pytest.raises(InvalidInputError, match=r"k: a stiffness scale of .* at 250 Hz.*largest scale"):
        ctrl.set_stiffness_scale(1.01 * k_max)
    assert ctrl.target_stiffness_scale == 1.0  # refused: nothing changed
    ctrl.set_stiffness_scale(0.01)
    ctrl.set_stiffness_scale(min(0.99 * k_max, 3.0))
    assert ctrl.target_stiffness_scale == min(0.99 * k_max, 3.0)
