"""The YuMi peg-in-hole task (es_impedance/envs/peg.py): scene geometry, Pinocchio and
MuJoCo agree on the arm + peg (so gravity compensation includes the payload), the law
equals CartesianESController's, the start pose, success criteria, and batched rollouts
equal to single-environment episodes."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
import es_impedance.envs  # noqa: F401
from es_impedance.envs.peg import PegConfig, PegInHole, build_peg_scene
from es_impedance.exceptions import InvalidInputError

DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def env():
    return PegInHole()


@pytest.fixture(scope="module")
def policy():
    return es.ESPolicy(3, (24, 24), (12, 12), seed=0)


def thetas_for(pi, n, seed=1, std=0.2):
    rng = np.random.default_rng(seed)
    return pi.get_params() + std * rng.standard_normal((n, pi.num_params))


def single_episode(env, pi, theta, qpos=None, steps=None):
    pi.set_params(theta)
    obs, _ = env.reset(options=None if qpos is None else {"qpos": qpos})
    total = 0.0
    for _ in range(steps or env.horizon):
        obs, r, _, truncated, info = env.step(pi.action(obs[:3], obs[3:]))
        total += r
    return total, info, obs


# ---------------------------------------------------------------------- scene
def test_scene_facts(env):
    m, c = env.model, env.config
    assert m.opt.timestep == 0.01 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert np.allclose(m.opt.gravity, [0, 0, -9.81])
    assert c.frame_skip == 5 and env.horizon == 200
    peg = m.geom("peg")
    assert peg.type == mujoco.mjtGeom.mjGEOM_CYLINDER and np.allclose(peg.size[:2], [0.023, 0.04])
    assert peg.condim == 1 and peg.margin == pytest.approx(0.002)
    mass = 2000 * math.pi * 0.023**2 * 0.08
    assert m.body("peg").mass[0] == pytest.approx(mass) and c.peg_mass == pytest.approx(mass)
    # the opening: inner faces of the four walls 25 mm from the centre, 40 mm deep
    cx, cy, top = env.hole_position
    inner = []
    for name, axis, sign in (("px", 0, 1), ("nx", 0, -1), ("py", 1, 1), ("ny", 1, -1)):
        g = m.geom(f"hole_wall_{name}")
        centre = (cx, cy)[axis]
        inner.append(sign * (g.pos[axis] - centre) - g.size[axis])
        assert g.pos[2] + g.size[2] == pytest.approx(top) and 2 * g.size[2] == pytest.approx(0.04)
    assert np.allclose(inner, 0.025)
    floor = m.geom("hole_floor")
    assert floor.pos[2] + floor.size[2] == pytest.approx(top - 0.04)
    # the peg tip site is 0.17 m from the flange along the flange z axis
    d = mujoco.MjData(m)
    d.qpos[:] = env.q_start
    mujoco.mj_forward(m, d)
    R = d.site("yumi_tool_r").xmat.reshape(3, 3)
    assert np.allclose(d.site("peg_tip").xpos, d.site("yumi_tool_r").xpos + R @ [0, 0, 0.17], atol=1e-12)


def test_pinocchio_matches_mujoco_with_the_peg(env):
    robot, m = env.robot, env.model
    d = mujoco.MjData(m)
    full = np.zeros((7, 7))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        assert np.abs(robot.mass_matrix(q) - full).max() < 1e-9
        assert np.abs(robot.gravity(q) - d.qfrc_bias).max() < 1e-9
        p, R = robot.forward_kinematics(q)
        assert np.allclose(p, d.site("peg_tip").xpos, atol=1e-9)
        assert np.allclose(R, d.site("peg_tip").xmat.reshape(3, 3), atol=1e-9)
    # the bare arm's model would miss the payload: the check can fail
    bare = es.load_robot("yumi_right")
    assert np.abs(bare.gravity(env.q_start) - robot.gravity(env.q_start)).max() > 0.1


def test_gravity_compensation_holds_the_arm(env, policy):
    zero = policy.get_params()
    zero[: policy.layout["potential"].stop] = 0.0  # Psi = 0 ...
    eta = policy.layout["eta"]
    zero[eta.offset:eta.stop] = 1e-3  # ... and S at its floor: u ~ 0
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    pi.set_params(zero)
    for comp in (True, False):
        ctrl = env.controller(pi)
        ctrl.gravity_compensation = comp
        d = mujoco.MjData(env.model)
        d.qpos[:] = env.q_start
        mujoco.mj_forward(env.model, d)
        p0 = env.robot.forward_kinematics(d.qpos)[0]
        for _ in range(100):  # 1 s at 100 Hz
            d.ctrl[:] = ctrl.torque(d.qpos, d.qvel)
            mujoco.mj_step(env.model, d)
        drift = np.linalg.norm(env.robot.forward_kinematics(d.qpos)[0] - p0)
        if comp:
            assert drift < 2e-3
        else:
            assert drift > 2e-2


def test_law_equals_cartesian_controller(env, policy):
    ctrl = env.controller(policy)
    assert ctrl.rot_stiffness == 4.0 and np.allclose(ctrl.goal_position, env.tip_goal)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = env.q_start + 0.1 * rng.standard_normal(7)
        qd = 0.3 * rng.standard_normal(7)
        kin = env.kinematics(q[None], qd[None])
        u = policy.action(kin.x[0], kin.law.xdot[0])
        tau = env.torque(kin, qd[None], u[None])[0][0]
        assert np.abs(tau - ctrl.torque(q, qd)).max() < 1e-10


def test_start_pose_and_goal(env):
    p, R = env.robot.forward_kinematics(env.q_start)
    assert np.allclose(p, env.hole_position + [0.1, 0.0, 0.1], atol=1e-8)
    assert np.allclose(R, DOWN, atol=1e-8)
    assert np.allclose(env.tip_goal, env.hole_position - [0, 0, 0.04])
    assert env.robot.within_limits(env.q_start)
    obs, info = env.reset()
    assert np.allclose(obs[:3], [0.1, 0.0, 0.14], atol=1e-8) and np.allclose(obs[3:], 0)
    assert info["rotation_error"] < 1e-8


def test_flange_control_frame():
    e = PegInHole(control_frame="flange")
    obs, info = e.reset()
    assert e.robot.tool_frame == "yumi_tool_r"
    # the policy's x is the flange error; the tip error follows from the peg geometry
    assert np.allclose(obs[:3], info["tip_error"], atol=1e-8)
    assert np.allclose(e.goal_position, e.tip_goal + [0, 0, 0.17])


def test_initial_joint_noise(env):
    noisy = PegInHole(initial_joint_noise=0.05)
    a, b = noisy.initial_qpos(7, 0), noisy.initial_qpos(7, 1)
    assert np.array_equal(a, noisy.initial_qpos(7, 0)) and not np.allclose(a, b)
    assert 0.01 < np.abs(a - noisy.q_start).max() < 0.3
    assert np.array_equal(env.initial_qpos(7, 3), env.q_start)
    o1, _ = noisy.reset(seed=4)
    o2, _ = noisy.reset(seed=4)
    o3, _ = noisy.reset(seed=5)
    assert np.array_equal(o1, o2) and not np.allclose(o1, o3)
    wild = PegInHole(initial_joint_noise=10.0)
    assert wild.robot.within_limits(wild.initial_qpos(0, 0))


# ---------------------------------------------------------------------- success
def test_insertion_depth_and_success_by_a_scripted_insertion(env):
    depth = env.insertion_depth
    c = env.hole_position
    assert depth(c - [0, 0, 0.04]) == pytest.approx(0.04)
    assert depth(c - [0, 0, 0.036]) == pytest.approx(0.036)
    assert depth(c + [0.03, 0, -0.01]) == 0.0  # outside the opening
    assert depth(c + [0, 0, 0.05]) == 0.0  # above it
    # a two-phase Cartesian spring (above the hole, then down) inserts the peg
    obs, info = env.reset()
    for t in range(env.horizon):
        x, v = obs[:3], obs[3:]
        target = np.array([0.0, 0.0, 0.06]) if t < 60 else np.zeros(3)
        obs, _, _, _, info = env.step(40.0 * (target - x) - 8.0 * v)
    assert info["max_insertion_depth"] > 0.035 and info["success"] and info["success_depth"]
    assert info["success_distance"] and info["distance"] < 0.005
    # hovering 10 mm above the opening: centred in x-y (the code's criterion holds) but
    # not inserted (the paper's criterion, the default, does not)
    obs, info = env.reset()
    for _ in range(80):
        obs, _, _, _, info = env.step(40.0 * ([0.0, 0.0, 0.05] - obs[:3]) - 8.0 * obs[3:])
    assert info["success_distance"] and not info["success_depth"] and not info["success"]
    assert info["max_insertion_depth"] == 0.0


# ---------------------------------------------------------------------- batched
def test_batched_equals_single_rollouts(policy):
    e = PegInHole(initial_joint_noise=0.02, horizon=40)
    thetas = thetas_for(policy, 3)
    res = e.rollout_population(policy, thetas, seed=11, record=True)
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=5)
    for p in range(3):
        total, info, obs = single_episode(e, pi, thetas[p], qpos=e.initial_qpos(11, p))
        assert res.returns[p] == pytest.approx(total, rel=1e-10)
        assert np.allclose(res.trajectories.obs[p, -1], obs, atol=1e-9)
        assert np.allclose(res.final_error[p], info["tip_error"], atol=1e-9)
        assert res.success[p] == info["success"]
        assert res.max_depth[p] == pytest.approx(info["max_insertion_depth"], abs=1e-12)
    # a slice evaluated with its offset draws the same initial states
    part = e.rollout_population(policy, thetas[1:], seed=11, member_offset=1)
    assert np.array_equal(part.returns, res.returns[1:])


def test_default_episode_is_stable_and_reported(env, policy):
    res = env.rollout_population(policy, thetas_for(policy, 2, seed=2))
    assert np.all(np.isfinite(res.returns)) and np.all(res.final_distance < 0.5)
    assert env.initial_action_within_limits(policy, thetas_for(policy, 2, seed=2)).all()


def test_hold_inner_loop_differs():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    th = pi.get_params()[None]
    a = PegInHole(horizon=20).rollout_population(pi, th)
    b = PegInHole(horizon=20, inner_loop="hold").rollout_population(pi, th)
    assert a.returns[0] != b.returns[0]


def test_gymnasium_registration():
    e = gym.make("es_impedance/PegInHole-v0", horizon=3)
    obs, _ = e.reset(seed=0)
    assert obs.shape == (6,)
    for _ in range(3):
        obs, r, term, trunc, info = e.step(np.zeros(3))
    assert trunc and not term and "torque_clipped" in info


# ---------------------------------------------------------------------- bad input
def test_bad_inputs(env, policy):
    with pytest.raises(InvalidInputError, match="peg_radius"):
        PegConfig(peg_radius=0.03)
    with pytest.raises(InvalidInputError, match="goal_depth"):
        PegConfig(goal_depth=0.05)
    with pytest.raises(InvalidInputError, match="control_frame"):
        PegConfig(control_frame="elbow")
    with pytest.raises(InvalidInputError, match="tool_rotation"):
        PegConfig(tool_rotation=np.eye(3) * 2)
    with pytest.raises(InvalidInputError, match="hole_position"):
        PegConfig(hole_position=(0.0, 0.0))
    with pytest.raises(InvalidInputError, match="dim 3"):
        pi2 = es.ESPolicy(2, (4,), (4,))
        env.rollout_population(pi2, pi2.get_params())
    env.reset()
    with pytest.raises(InvalidInputError, match="action"):
        env.step(np.zeros(2))
    with pytest.raises(InvalidInputError, match="qpos"):
        env.reset(options={"qpos": np.zeros(6)})
    with pytest.raises(InvalidInputError, match="options"):
        env.reset(options={"start": (0, 0)})


def test_paper_geometry_variant():
    m, robot = build_peg_scene(PegConfig(peg_radius=0.0115, hole_half_width=0.0125))
    assert np.allclose(m.geom("peg").size[:2], [0.0115, 0.04])
    assert m.geom("hole_wall_px").pos[0] - m.geom("hole_wall_px").size[0] == pytest.approx(0.38 + 0.0125)
    assert isinstance(robot.pin_model, pin.Model)
