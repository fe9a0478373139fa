"""A one-joint URDF: Pinocchio hands back its tool Jacobian as a (6,) vector; the loader's
agreement check, RobotModel.jacobian and the law's kinematics keep (6, 1), and the
Cartesian controller refuses the arm with a clear message (a 3-D tool position needs three
joints)."""

from __future__ import annotations

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.law import tool_kinematics
from es_impedance.exceptions import InvalidInputError

URDF = """<robot name="one">
  <link name="base"><inertial><mass value="1"/><origin xyz="0 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><mass value="1"/><origin xyz="0.2 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="2"/></joint>
  <joint name="flange" type="fixed"><parent link="arm"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
</robot>
"""


@pytest.fixture()
def one_joint(tmp_path):
    path = tmp_path / "one.urdf"
    path.write_text(URDF)
    return es.load_robot(str(path), armature=0.1)


def test_jacobian_keeps_its_shape_and_matches_the_geometry(one_joint):
    r = one_joint
    q = np.array([0.3])
    J = r.jacobian(q)
    assert J.shape == (6, 1)
    # tool at 0.4 m from the axis (the arm's origin is on it): v = w x p, w = e_z
    p, _ = r.forward_kinematics(q)
    np.testing.assert_allclose(J[:3, 0], np.cross([0.0, 0.0, 1.0], p), atol=1e-12)
    np.testing.assert_allclose(J[3:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    kin = tool_kinematics(r.pin_model, r.pin_data, r.tool_frame_id, q, np.array([0.5]))
    assert kin.J.shape == (6, 1)
    batch = tool_kinematics(r.pin_model, r.pin_data, r.tool_frame_id, np.full((4, 1), 0.3), np.full((4, 1), 0.5))
    np.testing.assert_allclose(batch.J, np.broadcast_to(J, (4, 6, 1)), atol=1e-14)


def test_controller_refuses_an_arm_of_one_joint(one_joint):
    with pytest.raises(InvalidInputError, match="at least 3 joints.*'one' with 1"):
        es.CartesianESController(one_joint, es.ESPolicy.from_impedance(100.0, damping=20.0))
