"""Robot models (es_impedance/robots): one MJCF file, MuJoCo and Pinocchio agree.

Every comparison here is also run against a model that violates it (a posed root body as
Pinocchio 4.1.0 mis-reads it, a perturbed link mass, armature left out, a Jacobian in the
wrong frame, a Coriolis factorisation that is not skew), to show the check can fail.
Why one module of this length: every test runs over the same loaded arms (fixture ``arms``).
"""

from __future__ import annotations

import dataclasses
from math import pi
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import es_impedance as es
from es_impedance.exceptions import InvalidInputError
from es_impedance.robots import RobotModel, load_robot, mjcf_path, robot_names

NAMES = ("yumi_right", "yumi_left")
N_CONFIGS = 200
TOL = 1e-9

# Reference table (shared/reference/yumi_irb14000.md), chain order j1, j2, j7, j3, j4, j5, j6.
REF_RANGE_DEG = [(-168.5, 168.5), (-143.5, 43.5), (-168.5, 168.5), (-123.5, 80.0),
                 (-290.0, 290.0), (-88.0, 138.0), (-229.0, 229.0)]
REF_VEL = [3.1416, 3.1416, 3.1416, 3.1416, 6.9813, 6.9813, 6.9813]
REF_J1 = {"yumi_right": ((0.05355, -0.0725, 0.41492), (-0.9795, -0.5682, -2.3155)),
          "yumi_left": ((0.05355, 0.0725, 0.41492), (0.9781, -0.5716, 2.3180))}
REF_FRAMES = [((0.03, 0, 0.1), (pi / 2, 0, 0)), ((-0.03, 0.17283, 0), (-pi / 2, 0, 0)),
              ((-0.04188, 0, 0.07873), (pi / 2, -pi / 2, 0)), ((0.0405, 0.16461, 0), (-pi / 2, 0, 0)),
              ((-0.027, 0, 0.10039), (pi / 2, 0, 0)), ((0.027, 0.029, 0), (-pi / 2, 0, 0))]
REF_FLANGE = ((0, 0, 0.007), (0, 0, pi))
REF_MASS = [1.687, 2.254, 1.148, 1.830, 0.684, 0.606, 0.072]
REF_INERTIA = [(.00596, .00577, .00265), (.01128, .01105, .00382), (.00331, .00320, .00134),
               (.00818, .00792, .00267), (.00168, .00162, .00050), (.00077, .00072, .00069),
               (2.4e-5, 2.0e-5, 2.0e-5)]
REF_GRIPPER_MASS = 0.564
REF_DAMPING = [1.06, 1.09, 0.61, 0.08, 0.08, 0.08, 0.10]
REF_TORQUE = [(-30, 30), (-30, 30), (-20, 30), (-10, 10), (-5, 5), (-5, 5), (-5, 5)]
MIRROR = np.diag([1.0, -1.0, 1.0])  # y -> -y, the body's sagittal plane
MIRROR_Q = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def side(name: str) -> str:
    return {"yumi_right": "r", "yumi_left": "l"}[name]


def rpy_matrix(roll, pitch, yaw):
    """Fixed-axis roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll), written out directly."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def quat_matrix(quat):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def random_configs(robot: RobotModel, n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    span = robot.upper - robot.lower
    return rng.uniform(robot.lower + margin * span, robot.upper - margin * span, size=(n, robot.nq))


@pytest.fixture(scope="module")
def arms() -> dict[str, RobotModel]:
    return {name: load_robot(name) for name in NAMES}


def disagreement(robot: RobotModel, qs, mj_model=None, frame=pin.LOCAL_WORLD_ALIGNED, seed=0) -> dict[str, float]:
    """Max abs difference between the RobotModel (Pinocchio) and MuJoCo over qs."""
    m = robot.mj_model if mj_model is None else mj_model
    d = mujoco.MjData(m)
    sid = robot.tool_site_id
    rng = np.random.default_rng(seed)
    full = np.zeros((robot.nq, robot.nq))
    jacp, jacr = np.zeros((3, robot.nq)), np.zeros((3, robot.nq))
    err = dict.fromkeys(("position", "rotation", "jacobian", "gravity", "rnea", "mass", "coriolis", "passive"), 0.0)
    for q in qs:
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        p, R = robot.forward_kinematics(q)
        err["position"] = max(err["position"], np.abs(p - d.site_xpos[sid]).max())
        err["rotation"] = max(err["rotation"], np.abs(R - d.site_xmat[sid].reshape(3, 3)).max())
        mujoco.mj_jacSite(m, d, jacp, jacr, sid)
        if frame == pin.LOCAL_WORLD_ALIGNED:
            J = robot.jacobian(q)
        else:
            J = pin.computeFrameJacobian(robot.pin_model, robot.pin_data, q, robot.tool_frame_id, frame)
        err["jacobian"] = max(err["jacobian"], np.abs(J - np.vstack([jacp, jacr])).max())
        err["gravity"] = max(err["gravity"], np.abs(robot.gravity(q) - d.qfrc_bias).max())
        zero = np.zeros(robot.nq)
        rnea = pin.rnea(robot.pin_model, robot.pin_data, q, zero, zero)
        err["rnea"] = max(err["rnea"], np.abs(rnea - d.qfrc_bias).max())
        mujoco.mj_fullM(m, d, full)
        err["mass"] = max(err["mass"], np.abs(robot.mass_matrix(q) - full).max())
        # Bias at a non-zero velocity: qfrc_bias = C(q, v) v + g(q); damping is passive.
        v = rng.normal(size=robot.nq)
        d.qvel[:] = v
        mujoco.mj_forward(m, d)
        bias = robot.coriolis_matrix(q, v) @ v + robot.gravity(q)
        err["coriolis"] = max(err["coriolis"], np.abs(bias - d.qfrc_bias).max())
        err["passive"] = max(err["passive"], np.abs(-robot.damping * v - d.qfrc_passive).max())
    return err


# ---------------------------------------------------------------------------- agreement
@pytest.mark.parametrize("name", NAMES)
def test_pinocchio_matches_mujoco_on_random_configurations(arms, name):
    robot = arms[name]
    qs = random_configs(robot, N_CONFIGS, seed=3 + NAMES.index(name))
    err = disagreement(robot, qs, seed=11)
    print(f"\n{name}: max |Pinocchio - MuJoCo| over {N_CONFIGS} configurations: "
          + ", ".join(f"{k} {v:.2e}" for k, v in err.items()))
    assert all(v <= TOL for v in err.values()), err


def _posed_root_xml(robot: RobotModel, tmp_path) -> str:
    text = robot.mjcf_path.read_text()
    old = '<body name="yumi_base" pos="0 0 0" quat="1 0 0 0">'
    assert old in text
    path = tmp_path / f"{robot.name}_posed_root.xml"
    path.write_text(text.replace(old, '<body name="yumi_base" pos="0.1 0.2 0.3" quat="0.9238795 0 0.3826834 0">'))
    return str(path)


def test_model_without_identity_root_would_disagree(arms, tmp_path):
    # The robot on a posed jointless root body: the layout the identity-root workaround
    # avoids. Pinocchio 4.1.0 drops that pose, MuJoCo keeps it.
    robot = arms["yumi_right"]
    path = _posed_root_xml(robot, tmp_path)
    posed_pin = pin.buildModelFromMJCF(path)
    posed = dataclasses.replace(robot, pin_model=posed_pin, pin_data=posed_pin.createData())
    err = disagreement(posed, random_configs(robot, 20, seed=5), mj_model=mujoco.MjModel.from_xml_path(path))
    if err["position"] <= TOL and pin.__version__ != "4.1.0":
        pytest.skip(f"pinocchio {pin.__version__} reads a posed root body correctly")
    assert err["position"] > 1e-2 and err["gravity"] > 1e-2, err


def test_each_comparison_detects_a_wrong_model(arms, tmp_path):
    robot = arms["yumi_left"]
    qs = random_configs(robot, 20, seed=6)
    # 1 % heavier link 5 in Pinocchio only: gravity and mass matrix must disagree.
    text = robot.mjcf_path.read_text().replace('mass="0.684"', 'mass="0.69084"')
    path = tmp_path / "heavier.xml"
    path.write_text(text)
    heavy_pin = pin.buildModelFromMJCF(str(path))
    heavy = dataclasses.replace(robot, pin_model=heavy_pin, pin_data=heavy_pin.createData())
    err = disagreement(heavy, qs)
    assert err["gravity"] > 1e-3 and err["mass"] > 1e-5 and err["position"] <= TOL
    # Armature left out of the mass matrix.
    bare_pin = robot.pin_model.copy()
    bare_pin.armature = np.zeros(robot.nq)
    bare = dataclasses.replace(robot, pin_model=bare_pin, pin_data=bare_pin.createData())
    assert disagreement(bare, qs)["mass"] == pytest.approx(0.04, rel=1e-9)
    # A Jacobian in the tool frame (LOCAL) instead of world axes.
    assert disagreement(robot, qs, frame=pin.LOCAL)["jacobian"] > 1e-2


# ---------------------------------------------------------------------------- reference data
@pytest.mark.parametrize("name", NAMES)
def test_limits_damping_torques_match_reference(arms, name):
    robot = arms[name]
    np.testing.assert_allclose(np.rad2deg(np.c_[robot.lower, robot.upper]), REF_RANGE_DEG, rtol=0, atol=1e-9)
    np.testing.assert_allclose(robot.pin_model.lowerPositionLimit, robot.lower, rtol=0, atol=0)
    np.testing.assert_allclose(robot.pin_model.upperPositionLimit, robot.upper, rtol=0, atol=0)
    np.testing.assert_array_equal(robot.velocity_limit, REF_VEL)
    np.testing.assert_array_equal(np.c_[robot.torque_lower, robot.torque_upper], REF_TORQUE)
    np.testing.assert_array_equal(robot.damping, REF_DAMPING)
    np.testing.assert_array_equal(robot.armature, np.full(7, 0.04))
    np.testing.assert_array_equal(robot.pin_model.armature, robot.armature)
    m = robot.mj_model
    # Actuators: one motor per joint, in chain order, torque limits enforced.
    assert m.nu == 7 and all(m.actuator_trnid[a, 0] == a for a in range(7))
    assert all(m.actuator(a).name == f"yumi_motor_{j.split('_')[2]}_{j[-1]}" for a, j in enumerate(robot.joint_names))
    assert np.all(m.actuator_ctrllimited == 1) and np.all(m.actuator_gear[:, 0] == 1.0)
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(robot.pin_model.gravity.linear, [0.0, 0.0, -9.81])
    assert robot.nq == 7 and len(robot.joint_names) == 7
    assert [n.split("_")[2] for n in robot.joint_names] == ["1", "2", "7", "3", "4", "5", "6"]


@pytest.mark.parametrize("name", NAMES)
def test_masses_and_inertias_match_reference(arms, name):
    robot = arms[name]
    m, s = robot.mj_model, side(name)
    for k in range(7):
        body = m.body(f"yumi_link_{k + 1}_{s}")
        assert body.mass[0] == REF_MASS[k]
        np.testing.assert_array_equal(body.inertia, REF_INERTIA[k])
        np.testing.assert_array_equal(body.iquat, [1, 0, 0, 0])  # principal axes = link axes
    gripper = m.body(f"yumi_gripper_{s}")
    assert gripper.mass[0] == REF_GRIPPER_MASS
    arm_mass = sum(REF_MASS)
    moving = sum(m.body_mass[m.body(f"yumi_link_1_{s}").id:])
    pin_moving = sum(robot.pin_model.inertias[i].mass for i in range(1, 8))
    assert moving == pytest.approx(arm_mass + REF_GRIPPER_MASS, abs=1e-12)
    assert pin_moving == pytest.approx(moving, abs=1e-12)
    assert arm_mass == pytest.approx(8.3, abs=0.05) and moving == pytest.approx(8.8, abs=0.05)


@pytest.mark.parametrize("name", NAMES)
def test_frames_match_reference_table(arms, name):
    robot = arms[name]
    m, s = robot.mj_model, side(name)
    xyz, rpy = REF_J1[name]
    frames = [(xyz, rpy)] + REF_FRAMES + [REF_FLANGE]
    bodies = [f"yumi_link_{k}_{s}" for k in range(1, 8)] + [f"yumi_gripper_{s}"]
    for body, (xyz, rpy) in zip(bodies, frames):
        b = m.body(body)
        np.testing.assert_allclose(b.pos, xyz, rtol=0, atol=1e-15, err_msg=body)
        np.testing.assert_allclose(quat_matrix(b.quat), rpy_matrix(*rpy), rtol=0, atol=1e-14, err_msg=body)
    # The root sits at the world origin with identity pose; every joint turns about local z.
    base = m.body("yumi_base")
    np.testing.assert_array_equal(base.pos, 0.0)
    np.testing.assert_array_equal(base.quat, [1, 0, 0, 0])
    np.testing.assert_array_equal(m.jnt_axis, np.tile([0.0, 0.0, 1.0], (7, 1)))
    assert np.all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) and np.all(m.jnt_limited == 1)
    # Tool site at the flange / gripper base.
    site = m.site(robot.tool_frame)
    assert site.bodyid[0] == m.body(f"yumi_gripper_{s}").id
    np.testing.assert_array_equal(site.pos, 0.0)
    np.testing.assert_array_equal(site.quat, [1, 0, 0, 0])


def test_left_arm_mirrors_right(arms):
    right, left = arms["yumi_right"], arms["yumi_left"]
    mr, ml = right.mj_model, left.mj_model
    b_r, b_l = mr.body("yumi_link_1_r"), ml.body("yumi_link_1_l")
    np.testing.assert_array_equal(b_l.pos, MIRROR @ b_r.pos)
    # The published rpy of the two j1 frames are mirror images to within 0.004 rad.
    R_r, R_l = quat_matrix(b_r.quat), quat_matrix(b_l.quat)
    angle = np.linalg.norm(pin.log3(R_l.T @ (MIRROR @ R_r @ MIRROR)))
    assert angle < 5e-3
    assert np.linalg.norm(pin.log3(R_l.T @ R_r)) > 1.0  # not merely the same frame
    # Beyond j1 the two chains are identical.
    for name_r in [f"yumi_link_{k}_r" for k in range(2, 8)] + ["yumi_gripper_r"]:
        name_l = name_r[:-1] + "l"
        np.testing.assert_array_equal(mr.body(name_r).pos, ml.body(name_l).pos)
        np.testing.assert_array_equal(mr.body(name_r).quat, ml.body(name_l).quat)
    # So the mirrored joint vector puts the left tool at the mirror image of the right
    # tool, up to the j1 mismatch (a few mm).
    worst = 0.0
    for q in random_configs(right, 200, seed=8):
        p_r, _ = right.forward_kinematics(q)
        p_l, _ = left.forward_kinematics(MIRROR_Q * q)
        worst = max(worst, np.abs(p_l - MIRROR @ p_r).max())
    assert worst < 5e-3
    np.testing.assert_array_equal(left.lower, right.lower)
    np.testing.assert_array_equal(left.upper, right.upper)


# ---------------------------------------------------------------------------- home posture
def _capsules(robot: RobotModel, q):
    """Each robot geom as a capsule (segment a-b, radius r) in world coordinates;
    boxes are enclosed by a capsule along their z axis."""
    m = robot.mj_model
    d = robot.make_mj_data(q)
    out = {}
    for g in range(m.ngeom):
        size, axis, c = m.geom_size[g], d.geom_xmat[g].reshape(3, 3)[:, 2], d.geom_xpos[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            half, radius = size[2], float(np.hypot(size[0], size[1]))
        else:
            half, radius = size[1], size[0]
        out[m.geom(g).name] = (c - half * axis, c + half * axis, radius)
    return out


def _segment_distance(p1, q1, p2, q2) -> float:
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    denom = a * e - b * b
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0) if denom > 1e-14 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, np.clip(-c / a, 0.0, 1.0)
    elif t > 1.0:
        t, s = 1.0, np.clip((b - c) / a, 0.0, 1.0)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


def test_segment_distance_helper():
    z = np.zeros(3)
    assert _segment_distance(z, np.array([1.0, 0, 0]), np.array([0.5, 1, -1]), np.array([0.5, 1, 1])) == pytest.approx(1.0)
    assert _segment_distance(z, np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), np.array([3.0, 0, 0])) == pytest.approx(1.0)
    assert _segment_distance(z, np.array([0, 0, 1.0]), np.array([-1.0, 0, 0.5]), np.array([1.0, 0, 0.5])) == 0.0


def _min_clearance(caps_a: dict, caps_b: dict) -> float:
    return min(
        _segment_distance(a0, a1, b0, b1) - ra - rb
        for a0, a1, ra in caps_a.values()
        for b0, b1, rb in caps_b.values()
    )


def test_home_posture_is_usable(arms):
    right, left = arms["yumi_right"], arms["yumi_left"]
    tools = {}
    for robot in (right, left):
        q = robot.q_home
        assert robot.within_limits(q)
        span = robot.upper - robot.lower
        assert np.all(np.minimum(q - robot.lower, robot.upper - q) >= 0.15 * span)
        p, R = robot.forward_kinematics(q)
        tools[robot.name] = p
        assert 0.3 <= p[0] <= 0.45  # in front of the torso (front face at x = 0.08)
        assert 0.15 <= p[2] <= 0.35  # above the base plane, below the shoulders
        assert R[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999  # gripper points down
        assert np.linalg.svd(robot.jacobian(q), compute_uv=False).min() > 0.1  # well away from singular
        d = robot.make_mj_data()
        np.testing.assert_allclose(d.site_xpos[robot.tool_site_id], p, rtol=0, atol=1e-12)
        # No geom touches the torso or a geom of its own arm two or more bodies away
        # (exact signed distances from MuJoCo; the chain order is the geom order).
        m = robot.mj_model
        fromto = np.zeros(6)
        clearance = min(
            mujoco.mj_geomDistance(m, d, i, j, 1.0, fromto)
            for i in range(m.ngeom) for j in range(i + 3, m.ngeom)
        )
        assert clearance > 0.0
    # The two arms do not cross: right tool on the right (y < 0), left on the left, and
    # their links (the torso excluded, it is shared) keep clear of each other.
    assert tools["yumi_right"][1] < -0.1 and tools["yumi_left"][1] > 0.1
    arm_r = {k: v for k, v in _capsules(right, right.q_home).items() if "torso" not in k}
    arm_l = {k: v for k, v in _capsules(left, left.q_home).items() if "torso" not in k}
    assert _min_clearance(arm_r, arm_l) > 0.02  # the closest pair: the two shoulders (link 1)
    arm_r.pop("yumi_link_1_r"), arm_l.pop("yumi_link_1_l")
    assert _min_clearance(arm_r, arm_l) > 0.15  # then the upper arms (link 2), 0.19 m
    # The same check flags q = 0, where the YuMi arms cross in front of the body.
    zero = np.zeros(7)
    assert right.forward_kinematics(zero)[0][1] > left.forward_kinematics(zero)[0][1]
    arm_r0 = {k: v for k, v in _capsules(right, zero).items() if "torso" not in k}
    arm_l0 = {k: v for k, v in _capsules(left, zero).items() if "torso" not in k}
    assert _min_clearance(arm_r0, arm_l0) < 0.0


# ---------------------------------------------------------------------------- dynamics structure
@pytest.mark.parametrize("name", NAMES)
def test_mdot_minus_2c_is_skew(arms, name):
    robot = arms[name]
    rng = np.random.default_rng(21)
    h = 1e-6
    worst_matrix = worst_scalar = 0.0
    bad_matrix = bad_scalar = np.inf
    for q in random_configs(robot, 50, seed=22, margin=0.01):
        v = rng.normal(size=7)
        mdot = (robot.mass_matrix(q + h * v) - robot.mass_matrix(q - h * v)) / (2 * h)
        C = robot.coriolis_matrix(q, v)
        scale = max(1.0, np.abs(mdot).max())
        worst_matrix = max(worst_matrix, np.abs(mdot - C - C.T).max() / scale)
        worst_scalar = max(worst_scalar, abs(v @ (mdot - 2 * C) @ v) / scale)
        # A factorisation with the same torques C v but not skew: C + a b^T with b ⟂ v.
        b = rng.normal(size=7)
        b -= (b @ v) / (v @ v) * v
        C_other = C + np.outer(rng.normal(size=7), b)
        assert np.allclose(C_other @ v, C @ v, atol=1e-12)
        bad_matrix = min(bad_matrix, np.abs(mdot - C_other - C_other.T).max() / scale)
        bad_scalar = min(bad_scalar, abs(v @ (mdot - C) @ v) / scale)  # half the Coriolis term
    assert worst_matrix < 1e-7 and worst_scalar < 1e-7, (worst_matrix, worst_scalar)
    assert bad_matrix > 1e-3 and bad_scalar > 1e-5, (bad_matrix, bad_scalar)


@pytest.mark.parametrize("name", NAMES)
def test_mass_matrix_is_symmetric_positive_definite(arms, name):
    robot = arms[name]
    for q in random_configs(robot, 50, seed=31):
        M = robot.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() >= 0.04  # armature alone bounds it below


# ---------------------------------------------------------------------------- errors
def test_unknown_robot_lists_known_names():
    with pytest.raises(InvalidInputError) as info:
        load_robot("yumi_middle")
    msg = str(info.value)
    assert "yumi_middle" in msg and "yumi_right" in msg and "yumi_left" in msg
    with pytest.raises(ValueError, match="known robots"):
        es.load_robot(3)
    assert set(NAMES) <= set(robot_names())


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(6), r"shape \(7,\).*got shape \(6,\)"),
        (np.zeros((7, 1)), r"got shape \(7, 1\)"),
        (np.zeros((2, 7)), r"got shape \(2, 7\)"),
        ([0, 0, np.nan, 0, 0, 0, 0], r"finite.*nan at index 2 \(yumi_joint_7_r\)"),
        ([0, 0, 0, 0, 0, 0, np.inf], r"finite.*inf at index 6"),
        ("seven", r"expected an array of 7"),
        ([None] * 7, r"finite.*nan at index 0"),
    ],
)
def test_bad_joint_vectors_raise(arms, bad, match):
    robot = arms["yumi_right"]
    for method in (robot.check_q, robot.forward_kinematics, robot.jacobian, robot.gravity,
                   robot.mass_matrix, robot.make_mj_data):
        with pytest.raises(InvalidInputError, match=match):
            method(bad)
    with pytest.raises(InvalidInputError, match="^q:"):
        robot.coriolis_matrix(bad, np.zeros(7))
    with pytest.raises(InvalidInputError, match="^qdot:"):
        robot.coriolis_matrix(np.zeros(7), bad)


def test_ik_bad_targets_raise(arms):
    robot = arms["yumi_right"]
    with pytest.raises(InvalidInputError, match="p_target.*shape \\(3,\\)"):
        robot.ik([0.3, 0.1])
    with pytest.raises(InvalidInputError, match="p_target"):
        robot.ik([0.3, np.nan, 0.2])
    with pytest.raises(InvalidInputError, match="R_target.*rotation"):
        robot.ik([0.38, -0.2, 0.25], 2 * np.eye(3))
    with pytest.raises(InvalidInputError, match="R_target.*rotation"):
        robot.ik([0.38, -0.2, 0.25], np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInputError, match="q0"):
        robot.ik([0.38, -0.2, 0.25], q0=np.zeros(3))
    with pytest.raises(InvalidInputError, match="max_iter"):
        robot.ik([0.38, -0.2, 0.25], max_iter=0)
    with pytest.raises(InvalidInputError, match="restarts"):
        robot.ik([0.38, -0.2, 0.25], restarts=-1)
    with pytest.raises(InvalidInputError, match="out of reach"):
        robot.ik([1.5, -0.2, 0.3], restarts=2, max_iter=100)


# ---------------------------------------------------------------------------- inverse kinematics
@pytest.mark.parametrize("name", NAMES)
def test_ik_round_trip(arms, name):
    robot = arms[name]
    for q_true in random_configs(robot, 8, seed=41, margin=0.1):
        p, R = robot.forward_kinematics(q_true)
        q = robot.ik(p, R)
        assert robot.within_limits(q)
        p_sol, R_sol = robot.forward_kinematics(q)
        assert np.linalg.norm(p_sol - p) < 1e-8
        assert np.linalg.norm(pin.log3(R_sol.T @ R)) < 1e-8
        q_pos = robot.ik(p, q0=q_true + 0.05)
        assert np.linalg.norm(robot.forward_kinematics(q_pos)[0] - p) < 1e-8


def test_ik_reaches_a_task_pose_near_home(arms):
    # The peg task starts by IK: 8 cm in front of and above home, gripper down.
    for robot in arms.values():
        p_home, R_home = robot.forward_kinematics(robot.q_home)
        target = p_home + np.array([0.05, 0.0, 0.05])
        q = robot.ik(target, R_home, restarts=0)
        np.testing.assert_allclose(robot.forward_kinematics(q)[0], target, rtol=0, atol=1e-8)
        assert np.abs(q - robot.q_home).max() < 0.6  # stays on the home branch


# ---------------------------------------------------------------------------- packaging
def test_model_files_ship_with_the_package():
    import es_impedance.robots as robots_pkg

    pkg_dir = Path(robots_pkg.__file__).parent
    for name in NAMES:
        path = mjcf_path(name)
        assert path.is_file() and path.parent == pkg_dir and path.suffix == ".xml"
    robot = es.load_robot("yumi_right")
    assert isinstance(robot, es.RobotModel) and robot.mjcf_path == mjcf_path("yumi_right")
    with pytest.raises(ValueError):
        robot.q_home[0] = 1.0  # read-only
