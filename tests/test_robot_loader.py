"""RobotSpec (data, JSON round trip) and load_robot from a name, a spec or a user's file.

Each refusal of the loader is shown on a file written here that has exactly that defect;
the same file without the defect loads (so the test fails if the loader stops refusing,
and also if it refuses good files).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import es_impedance as es
from es_impedance.exceptions import InvalidInputError, RobotModelError
from es_impedance.robots import BUILTIN_SPECS, RobotSpec, check_agreement, load_robot, resolve_spec, robot_names

import robot_files as rf


# ---------------------------------------------------------------------------- RobotSpec
@pytest.mark.parametrize("name", sorted(BUILTIN_SPECS))
def test_builtin_specs_round_trip_through_json(name):
    spec = BUILTIN_SPECS[name]
    text = json.dumps(spec.to_dict())
    back = RobotSpec.from_dict(json.loads(text))
    assert back == spec and hash(back) == hash(spec)
    assert RobotSpec.from_json(spec.to_json()) == spec


def test_custom_spec_round_trip_and_fields():
    spec = RobotSpec(name="arm", file="/tmp/arm.urdf", joints=["a", "b", "c"], tool_frame="tool0",
                     tool_pos=[0, 0, 0.1], tool_quat=[0, 0, 0, 1], home=np.array([0.1, 0.2, 0.3]),
                     torque_limit=5, velocity_limit=[1, 2, 3], armature=[0.0, 0.1, 0.1],
                     base_pos=(1, 2, 3), base_quat=(math.cos(0.3), 0, 0, math.sin(0.3)))
    assert spec.joints == ("a", "b", "c") and spec.torque_limit == (5.0, 5.0, 5.0)
    assert spec.home == (0.1, 0.2, 0.3) and spec.has_tool_offset
    assert RobotSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "other"


@pytest.mark.parametrize("kwargs, match", [
    (dict(name=""), r"name: expected a non-empty string"),
    (dict(file=3), r"file: expected a non-empty string"),
    (dict(joints="j1"), r"joints: expected a sequence"),
    (dict(joints=["a", "a"]), r"more than once"),
    (dict(tool_quat=(1, 1, 0, 0)), r"tool_quat: expected a unit quaternion"),
    (dict(base_pos=(0, 0)), r"base_pos: expected 3 numbers"),
    (dict(joints=["a", "b"], home=[0, 0, 0]), r"home: expected 2 numbers"),
    (dict(torque_limit=[1, -1]), r"torque_limit: expected values > 0"),
    (dict(velocity_limit=[1, float("nan")]), r"velocity_limit: expected finite"),
    (dict(armature=[1, 2], home=[1, 2, 3]), r"one value per joint"),
])
def test_spec_validation_names_the_field(kwargs, match):
    base = dict(name="arm", file="arm.urdf")
    with pytest.raises(InvalidInputError, match=match):
        RobotSpec(**{**base, **kwargs})


def test_from_dict_rejects_unknown_and_missing_fields():
    data = BUILTIN_SPECS["panda"].to_dict()
    with pytest.raises(InvalidInputError, match=r"unknown RobotSpec field\(s\) \['colour'\]"):
        RobotSpec.from_dict({**data, "colour": "white"})
    with pytest.raises(InvalidInputError, match=r"missing RobotSpec field\(s\) \['file'\]"):
        RobotSpec.from_dict({"name": "x"})


def test_builtin_names():
    assert set(robot_names()) == {"yumi_right", "yumi_left", "panda", "panda_hand"}


# ---------------------------------------------------------------------------- loading
def test_load_by_name_spec_and_overrides_agree():
    by_name = load_robot("panda")
    by_spec = es.load_robot(BUILTIN_SPECS["panda"])
    assert by_name.spec == by_spec.spec == BUILTIN_SPECS["panda"]
    q = by_name.q_home + 0.1
    np.testing.assert_array_equal(by_name.mass_matrix(q), by_spec.mass_matrix(q))
    home = np.array(by_name.q_home) + 0.05
    moved = load_robot("panda", home=home, torque_limit=10.0)
    np.testing.assert_array_equal(moved.q_home, home)
    np.testing.assert_array_equal(moved.torque_upper, 10.0)
    np.testing.assert_array_equal(moved.mj_model.actuator_ctrlrange[:, 1], 10.0)
    assert moved.spec.home == tuple(home)
    with pytest.raises(InvalidInputError, match=r"unknown keyword\(s\) \['tool'\]"):
        load_robot("panda", tool="x")
    with pytest.raises(InvalidInputError, match=r"home: expected joint values within the limits.*panda_joint4"):
        load_robot("panda", home=np.zeros(7))  # joint 4 of the Panda excludes 0


def test_unknown_name_and_missing_file():
    with pytest.raises(InvalidInputError, match=r"known robots.*'panda'"):
        load_robot("kuka")
    with pytest.raises(InvalidInputError, match=r"no such model file"):
        load_robot("/nonexistent/arm.urdf")


def test_base_pose_moves_the_arm_in_both_models():
    base_pos, yaw = np.array([0.5, -0.2, 0.1]), 0.7
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    plain, posed = load_robot("panda"), load_robot("panda", base_pos=base_pos, base_quat=quat)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    q = plain.q_home + 0.2
    p0, R0 = plain.forward_kinematics(q)
    p1, R1 = posed.forward_kinematics(q)
    np.testing.assert_allclose(p1, base_pos + Rz @ p0, atol=1e-12)
    np.testing.assert_allclose(R1, Rz @ R0, atol=1e-12)
    d = posed.make_mj_data(q)
    np.testing.assert_allclose(d.site_xpos[posed.tool_site_id], p1, atol=1e-12)


# ---------------------------------------------------------------------------- a user's URDF
def test_user_urdf_loads_by_path(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    arm = es.load_robot(str(path), tool_frame="tool0", joints=None, home=None)
    assert arm.nq == 6 and arm.joint_names == tuple(f"joint{k}" for k in range(1, 7))
    assert arm.name == "arm6" and arm.tool_frame == "tool0"
    # no home: the mid-range (all zeros here) is singular, so the loader's searched posture
    assert arm.home_source.startswith("the best-conditioned") and np.abs(arm.q_home).max() > 0.1
    np.testing.assert_array_equal(arm.torque_upper, rf.EFFORT)
    np.testing.assert_array_equal(arm.velocity_limit, rf.VELOCITY)
    np.testing.assert_array_equal(arm.damping, 0.1)
    assert arm.mj_model.nu == 6 and arm.mj_model.actuator(0).name == "joint1_motor"
    # tool0 is 0.08 m along z of link6 in both models.
    d = arm.make_mj_data(np.array(rf.HOME6))
    p, R = arm.forward_kinematics(np.array(rf.HOME6))
    np.testing.assert_allclose(d.site_xpos[arm.tool_site_id], p, atol=1e-12)
    link6 = arm.mj_model.body("link6").id
    np.testing.assert_allclose(p, d.xpos[link6] + d.xmat[link6].reshape(3, 3) @ [0, 0, 0.08], atol=1e-12)
    qs = np.random.default_rng(0).uniform(arm.lower, arm.upper, size=(50, 6))
    check_agreement(arm, qs, tol=1e-12)
    # Default tool (none given): the leaf of the chain, after the fixed joint.
    assert es.load_robot(path).tool_frame == "tool0"


def test_user_urdf_subset_of_joints_locks_the_rest(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    arm = load_robot(path, tool_frame="tool0", joints=["joint1", "joint2", "joint3", "joint5"])
    full = load_robot(path, tool_frame="tool0")
    assert arm.nq == 4
    q4 = np.array([0.3, 0.5, -1.0, 0.7])
    q6 = np.array([0.3, 0.5, -1.0, 0.0, 0.7, 0.0])
    np.testing.assert_allclose(arm.forward_kinematics(q4)[0], full.forward_kinematics(q6)[0], atol=1e-12)
    with pytest.raises(RobotModelError, match=r"expected chain order"):
        load_robot(path, tool_frame="tool0", joints=["joint2", "joint1", "joint3"])
    with pytest.raises(RobotModelError, match=r"no joint named 'joint9'"):
        load_robot(path, tool_frame="tool0", joints=["joint1", "joint9"])
    with pytest.raises(RobotModelError, match=r"joint 'joint6' does not move the tool frame"):
        load_robot(path, tool_frame="link4", joints=["joint1", "joint6"])


# ---------------------------------------------------------------------------- one bad file per failure mode
def test_missing_tool_frame(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    with pytest.raises(RobotModelError, match=r"tool_frame: no frame named 'flange'.*'tool0'"):
        load_robot(path, tool_frame="flange")
    load_robot(path, tool_frame="tool0")


def test_continuous_joint_is_refused(tmp_path):
    types = ["revolute"] * 5 + ["continuous"]
    path = rf.write(tmp_path, "cont.urdf", rf.arm6_urdf(joint_types=types))
    with pytest.raises(RobotModelError, match=r"joint 'joint6' is a continuous.*nq = 2"):
        load_robot(path, tool_frame="tool0")


def test_non_one_dof_joint_is_refused(tmp_path):
    path = rf.write(tmp_path, "ball.xml", rf.mini_mjcf(j1_type="ball", j1_extra="",
                                                      actuators=rf.MOTORS3.split("/>", 1)[1]))
    with pytest.raises(RobotModelError, match=r"joint 'j1' is not a 1-DOF revolute or prismatic joint.*nq = 4"):
        load_robot(path, tool_frame="tip", velocity_limit=1.0)
    load_robot(rf.write(tmp_path, "good.xml", rf.mini_mjcf()), tool_frame="tip", velocity_limit=1.0)


def test_floating_base_is_refused(tmp_path):
    path = rf.write(tmp_path, "float.urdf", rf.arm6_urdf(floating=True))
    with pytest.raises(RobotModelError, match=r"floating base: joint 'float'"):
        load_robot(path, tool_frame="tool0")
    text = rf.mini_mjcf().replace('<body name="root" pos="0 0 0" quat="1 0 0 0">',
                                  '<body name="root" pos="0 0 0" quat="1 0 0 0"><freejoint name="free"/>')
    with pytest.raises(RobotModelError, match=r"floating base: joint 'free'"):
        load_robot(rf.write(tmp_path, "float.xml", text), tool_frame="tip", velocity_limit=1.0)


def test_links_without_inertia_are_refused(tmp_path):
    path = rf.write(tmp_path, "massless.urdf", rf.arm6_urdf(drop_inertial=(5,)))
    with pytest.raises(RobotModelError, match=r"no inertias: joint 'joint6' moves no mass"):
        load_robot(path, tool_frame="tool0")
    # A massless link in the middle: every joint still moves mass, but MuJoCo refuses a
    # moving body without inertia; the error says so and names the link.
    with pytest.raises(RobotModelError, match=r"no inertias: .*'link3'"):
        load_robot(rf.write(tmp_path, "mid.urdf", rf.arm6_urdf(drop_inertial=(2,))), tool_frame="tool0")
    load_robot(rf.write(tmp_path, "full.urdf", rf.arm6_urdf()), tool_frame="tool0")


def test_missing_limits_are_refused_naming_the_keyword(tmp_path):
    path = rf.write(tmp_path, "noeffort.urdf", rf.arm6_urdf(effort=False))
    with pytest.raises(RobotModelError, match=r"no torque limits.*pass torque_limit="):
        load_robot(path, tool_frame="tool0")
    assert load_robot(path, tool_frame="tool0", torque_limit=3.0).torque_upper.tolist() == [3.0] * 6
    path = rf.write(tmp_path, "novel.urdf", rf.arm6_urdf(velocity=False))
    with pytest.raises(RobotModelError, match=r"no joint speed limits.*pass velocity_limit="):
        load_robot(path, tool_frame="tool0")
    mj = rf.write(tmp_path, "nomotor.xml", rf.mini_mjcf(actuators=""))
    with pytest.raises(RobotModelError, match=r"no torque limits for joint\(s\) \['j1', 'j2', 'j3'\]"):
        load_robot(mj, tool_frame="tip", velocity_limit=1.0)
    arm = load_robot(mj, tool_frame="tip", velocity_limit=1.0, torque_limit=[5, 5, 2])
    assert arm.mj_model.nu == 3 and arm.torque_lower.tolist() == [-5, -5, -2]


def test_unlimited_joint_is_refused(tmp_path):
    path = rf.write(tmp_path, "unlimited.xml", rf.mini_mjcf(j1_extra='axis="0 0 1" limited="false"'))
    with pytest.raises(RobotModelError, match=r"joint\(s\) \['j1'\] have no position limits"):
        load_robot(path, tool_frame="tip", velocity_limit=1.0)


def test_parser_disagreement_is_named(tmp_path):
    # The robot on a posed first jointless body: Pinocchio 4.1.0 drops that pose, MuJoCo
    # keeps it; the loader names the first quantity that differs.
    path = rf.write(tmp_path, "posed.xml", rf.mini_mjcf(root_pos="0.1 0.2 0.3"))
    with pytest.raises(RobotModelError, match=r"disagree on the tool position x at configuration 0.*identity-pose root"):
        load_robot(path, tool_frame="tip", velocity_limit=1.0)


def test_unreadable_file(tmp_path):
    path = rf.write(tmp_path, "broken.urdf", "<robot name='x'><link name='a'>")
    with pytest.raises(RobotModelError, match=r"cannot read this URDF file"):
        load_robot(path)


def test_armature_override_reaches_both_models(tmp_path):
    path = rf.write(tmp_path, "arm6.urdf", rf.arm6_urdf())
    bare = load_robot(path, tool_frame="tool0")
    arm = load_robot(path, tool_frame="tool0", armature=[0.1, 0.1, 0.05, 0.02, 0.02, 0.01])
    np.testing.assert_array_equal(bare.armature, 0.0)
    np.testing.assert_array_equal(arm.mj_model.dof_armature, [0.1, 0.1, 0.05, 0.02, 0.02, 0.01])
    q = np.array(rf.HOME6)
    np.testing.assert_allclose(np.diag(arm.mass_matrix(q) - bare.mass_matrix(q)), arm.armature, atol=1e-12)
    np.testing.assert_array_equal(arm.mj_spec().compile().dof_armature, arm.armature)


def test_spec_json_file_resolves_its_model_relative_to_itself(tmp_path, monkeypatch):
    sub = tmp_path / "robots"
    sub.mkdir()
    rf.write(sub, "arm6.urdf", rf.arm6_urdf())
    (sub / "arm6.json").write_text(RobotSpec(name="mine", file="arm6.urdf", tool_frame="tool0").to_json())
    monkeypatch.chdir(tmp_path)  # not the spec's folder
    arm = load_robot("robots/arm6.json")
    assert arm.name == "mine" and arm.mjcf_path == (sub / "arm6.urdf").resolve()
    with pytest.raises(InvalidInputError, match=r"no such RobotSpec file"):
        load_robot("robots/none.json")


def test_prismatic_joint_and_posed_base_on_a_user_urdf(tmp_path):
    types = ["revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"]
    path = rf.write(tmp_path, "arm_p.urdf", rf.arm6_urdf(joint_types=types))
    yaw = 0.4
    arm = load_robot(path, tool_frame="tool0", base_pos=(0.2, 0.1, 0.05), base_quat=(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)))
    assert arm.joint_names[2] == "joint3" and arm.mj_model.jnt_type[2] == 2  # mjJNT_SLIDE
    qs = np.random.default_rng(1).uniform(arm.lower, arm.upper, size=(30, 6))
    check_agreement(arm, qs, tol=1e-12)
    plain = load_robot(path, tool_frame="tool0")
    p0, p1 = plain.forward_kinematics(qs[0])[0], arm.forward_kinematics(qs[0])[0]
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(p1, [0.2, 0.1, 0.05] + Rz @ p0, atol=1e-12)


def test_position_servos_are_replaced_by_torque_motors_keeping_their_force_range(tmp_path):
    servos = ('<position joint="j1" kp="100" forcerange="-20 20"/><position joint="j2" kp="100" forcerange="-15 15"/>'
              '<position joint="j3" kp="50" forcerange="-7 7"/>')
    arm = load_robot(rf.write(tmp_path, "servo.xml", rf.mini_mjcf(actuators=servos)), tool_frame="tip",
                     velocity_limit=1.0)
    m = arm.mj_model
    assert m.nu == 3 and [m.actuator(a).name for a in range(3)] == ["j1_motor", "j2_motor", "j3_motor"]
    np.testing.assert_array_equal(arm.torque_upper, [20, 15, 7])
    np.testing.assert_array_equal(m.actuator_biastype, 0)  # no position feedback left in the model
    np.testing.assert_array_equal(m.actuator_gainprm[:, 0], 1.0)


def test_missing_mesh_names_the_file_and_the_package_uri_rule(tmp_path):
    text = rf.arm6_urdf().replace('<geometry><cylinder radius="0.03" length="0.1"/></geometry>',
                                  '<geometry><mesh filename="package://arm6/meshes/link.stl"/></geometry>', 1)
    with pytest.raises(RobotModelError, match=r"cannot compile.*link\.stl.*package:// URIs"):
        load_robot(rf.write(tmp_path, "mesh.urdf", text), tool_frame="tool0")
