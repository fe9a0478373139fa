"""Environments never lie (issue 7): MuJoCo's automatic reset after an instability is an
error, not a teleported state with a finite reward; impossible starts, overflowing actions
and insane controller states are refused with clear errors."""

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.envs.block2d import Block2DInsertion
from es_impedance.envs.stability import check_warnings, warning_counts


@pytest.fixture(scope="module")
def block():
    return Block2DInsertion()


def test_block_step_after_a_blown_up_start_raises_instead_of_teleporting(block):
    """reset(velocity 1e300): MuJoCo resets the state in the next step. Fails when the
    warning check after the step is removed (the step then returns a finite reward)."""
    block.reset(options={"velocity": (1e300, 0.0)})
    with pytest.raises(es.SimulationUnstableError, match="BADQVEL"):
        block.step(np.zeros(2))
    obs, _ = block.reset()  # a fresh episode is fine again (mj_resetData clears warnings)
    _, r, *_ = block.step(np.zeros(2))
    assert np.isfinite(r)


def test_block_rollout_with_an_unstable_member_raises(block):
    """A population member whose forces MuJoCo rejects (BADCTRL, auto reset) is reported,
    not returned as a finite return of the reset state."""
    env = Block2DInsertion(force_limit=1e15)
    wild = es.ESPolicy(2, (8, 8), (6, 6), seed=0, eta_init=1e13, eta_bounds=(1e-3, 1e14))
    tame = es.ESPolicy(2, (8, 8), (6, 6), seed=0)
    with pytest.raises(es.SimulationUnstableError, match="member 1"):
        env.rollout_population(wild, np.stack([tame.get_params(), wild.get_params()]))


def test_peg_step_after_an_unstable_state_raises():
    from es_impedance.envs.peg import PegInHole

    env = PegInHole()
    env.reset()
    env.data.qvel[:] = 1e300  # a broken state (as after a solver blow-up)
    with pytest.raises(es.SimulationUnstableError, match="unstable"):
        env.step(np.zeros(3))


def test_starts_inside_obstacles_or_outside_joint_limits_are_refused(block):
    with pytest.raises(es.InvalidInputError, match="inside 'block'|'block' inside"):
        block.reset(options={"start": (0.4, 0.05)})  # the block centre inside the upper wall
    with pytest.raises(es.InvalidInputError, match="inside"):
        block.rollout_population(es.ESPolicy(2, (8, 8), (6, 6), seed=0), es.ESPolicy(2, (8, 8), (6, 6)).get_params(),
                                 start=(0.4, 0.05))
    from es_impedance.envs.peg import PegInHole

    env = PegInHole()
    with pytest.raises(es.InvalidInputError, match="outside its limits"):
        env.reset(options={"qpos": np.full(7, 1e6)})


def test_rewards_stay_finite_for_every_accepted_action(block):
    block.reset()
    _, r, *_ = block.step(np.array([1e150, -1e150]))  # huge but |u|^2 representable
    assert np.isfinite(r)
    block.reset()
    with pytest.raises(es.InvalidInputError, match="overflows"):
        block.step(np.array([1e200, 0.0]))  # |u|^2 = inf: refused before the physics step


def test_check_warnings_names_the_warning():
    import mujoco

    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint type='slide'/><geom size='.1'/></body>"
                                       "</worldbody></mujoco>")
    d = mujoco.MjData(m)
    check_warnings(d, "fresh")  # no warning: nothing raised
    d.qvel[0] = np.inf
    mujoco.mj_step(m, d)
    assert warning_counts(d) == {"BADQVEL": 1}
    with pytest.raises(es.SimulationUnstableError, match="here: MuJoCo flagged"):
        check_warnings(d, "here")


def test_controller_refuses_joint_states_outside_a_sane_range():
    """q = 1e300 rad gave a finite torque. Fails when the range check is removed."""
    robot = es.load_robot("yumi_right")
    p, R = robot.forward_kinematics(robot.q_home)
    c = CartesianESController(robot, es.ESPolicy(3, (8, 8), (6, 6), seed=0), goal=(p, R))
    q = robot.q_home.copy()
    q[3] = 1e300
    with pytest.raises(es.InvalidInputError, match="more than pi rad outside its limits"):
        c.torque(q, np.zeros(7))
    q[3] = robot.upper[3] + 0.5  # a little beyond a limit (a probe, a measurement) is still a state
    assert np.isfinite(c.torque(q, np.zeros(7))).all()
    with pytest.raises(es.InvalidInputError, match="outside its limits"):
        c.terms(np.degrees(robot.q_home) * 10, np.zeros(7))
