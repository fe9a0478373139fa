<?xml version="1.0"?>
<!--
  ABB YuMi (IRB 14000), left arm: 7 revolute joints in chain order j1, j2, j7, j3, j4, j5, j6.

  Our own model, written for es_impedance from published numbers (see the project's
  reference sheet yumi_irb14000.md); no third-party model file was copied. This one file is
  the single source for MuJoCo (mujoco.MjModel.from_xml_path) and Pinocchio
  (pin.buildModelFromMJCF); load it through es_impedance.robots.load_robot("yumi_left").

  Frames. Each link body's pos/quat is the child joint frame relative to the parent link
  frame, taken from the published xyz / rpy; rpy is roll-pitch-yaw about FIXED axes,
  R = Rz(yaw) Ry(pitch) Rx(roll), written here as the unit quaternion (w x y z)
  q = qz(yaw) * qy(pitch) * qx(roll). Every joint turns about its local z axis.

  Root. The robot hangs from an identity-pose, jointless root body "yumi_base" (the YuMi
  body/torso frame at the world origin). Pinocchio 4.1.0's buildModelFromMJCF drops the
  pose of a first jointless body under <worldbody>; with an identity root nothing is lost
  and MuJoCo and Pinocchio agree to round-off.

  Inertia. Masses and principal moments are the reference values (CAD-like numbers of a
  public research model). The reference gives no centre-of-mass positions nor principal
  directions, so (an approximation, stated here): each link's centre of mass is placed at
  the midpoint of the segment from its joint origin to the next joint origin (the flange
  for link 7), and the principal axes are aligned with the link frame. The gripper
  (0.564 kg, fixed to the flange) has its centre of mass 0.04 m out along the flange z axis.
  The torso is welded to the world, so its mass never enters the arm dynamics; it gets a
  placeholder inertial (20 kg solid box) only because a body without one is rejected by the
  Pinocchio parser when inertiafromgeom="false".

  Joints: damping (N m s/rad) per the reference, armature 0.04 kg m^2 on every joint, ranges
  in degrees (compiler angle="degree"). Velocity limits (rad/s) have no MJCF attribute; they
  are stored in <custom><numeric name="max_joint_velocity">. Actuators: one direct torque
  motor per joint (gear 1) with the reference torque limits as ctrlrange (N m).

  Sites: "yumi_flange_l" and the tool (end-effector) site "yumi_tool_l" sit at the
  flange / gripper base: (0, 0, 0.007) and rpy (0, 0, pi) from link 7.

  Contacts: robot geoms have contype 1, conaffinity 0, so the arm never collides with
  itself or the torso but does collide with default scene geoms (contype = conaffinity = 1).
-->
<mujoco model="yumi_left">
  <compiler angle="degree" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <joint type="hinge" axis="0 0 1" armature="0.04" limited="true"/>
    <geom contype="1" conaffinity="0" condim="3" friction="0.8 0.005 0.0001"
          rgba="0.85 0.85 0.87 1"/>
    <motor gear="1" ctrllimited="true"/>
    <site size="0.01" group="3"/>
  </default>

  <worldbody>
    <light name="top" pos="0 0 2.0" dir="0 0 -1"/>
    <body name="yumi_base" pos="0 0 0" quat="1 0 0 0">
      <inertial pos="-0.02 0 0.2" mass="20" diaginertia="0.4373 0.3333 0.2373"/>
      <geom name="yumi_torso_l" type="box" pos="-0.02 0 0.2" size="0.1 0.16 0.2"
            rgba="0.6 0.6 0.62 1"/>
      <!-- joint 1: xyz (0.05355 0.0725 0.41492) rpy (0.9781 -0.5716 2.318) from body;
           range -168.5 .. 168.5 deg; max velocity 3.1416 rad/s -->
      <body name="yumi_link_1_l" pos="0.05355 0.0725 0.41492" quat="0.2176323598191854 0.40848028010665566 0.31343673436876324 0.8291787685847765">
        <joint name="yumi_joint_1_l" range="-168.5 168.5" damping="1.06"/>
        <inertial pos="0.015 0 0.05" mass="1.687" diaginertia="0.00596 0.00577 0.00265"/>
        <geom name="yumi_link_1_l" type="capsule" size="0.045" fromto="0 0 0 0.03 0 0.1"/>
        <!-- joint 2: xyz (0.03 0 0.1) rpy (pi/2, 0, 0) from link 1;
             range -143.5 .. 43.5 deg; max velocity 3.1416 rad/s -->
        <body name="yumi_link_2_l" pos="0.03 0 0.1" quat="0.7071067811865476 0.7071067811865475 0 0">
          <joint name="yumi_joint_2_l" range="-143.5 43.5" damping="1.09"/>
          <inertial pos="-0.015 0.08642 0" mass="2.254" diaginertia="0.01128 0.01105 0.00382"/>
          <geom name="yumi_link_2_l" type="capsule" size="0.04" fromto="0 0 0 -0.03 0.17283 0"/>
          <!-- joint 7: xyz (-0.03 0.17283 0) rpy (-pi/2, 0, 0) from link 2;
               range -168.5 .. 168.5 deg; max velocity 3.1416 rad/s -->
          <body name="yumi_link_3_l" pos="-0.03 0.17283 0" quat="0.7071067811865476 -0.7071067811865475 0 0">
            <joint name="yumi_joint_7_l" range="-168.5 168.5" damping="0.61"/>
            <inertial pos="-0.02094 0 0.03936" mass="1.148" diaginertia="0.00331 0.0032 0.00134"/>
            <geom name="yumi_link_3_l" type="capsule" size="0.038" fromto="0 0 0 -0.04188 0 0.07873"/>
            <!-- joint 3: xyz (-0.04188 0 0.07873) rpy (pi/2, -pi/2, 0) from link 3;
                 range -123.5 .. 80 deg; max velocity 3.1416 rad/s -->
            <body name="yumi_link_4_l" pos="-0.04188 0 0.07873" quat="0.5000000000000001 0.5 -0.5 0.4999999999999999">
              <joint name="yumi_joint_3_l" range="-123.5 80" damping="0.08"/>
              <inertial pos="0.02025 0.08231 0" mass="1.83" diaginertia="0.00818 0.00792 0.00267"/>
              <geom name="yumi_link_4_l" type="capsule" size="0.036" fromto="0 0 0 0.0405 0.16461 0"/>
              <!-- joint 4: xyz (0.0405 0.16461 0) rpy (-pi/2, 0, 0) from link 4;
                   range -290 .. 290 deg; max velocity 6.9813 rad/s -->
              <body name="yumi_link_5_l" pos="0.0405 0.16461 0" quat="0.7071067811865476 -0.7071067811865475 0 0">
                <joint name="yumi_joint_4_l" range="-290 290" damping="0.08"/>
                <inertial pos="-0.0135 0 0.05019" mass="0.684" diaginertia="0.00168 0.00162 0.0005"/>
                <geom name="yumi_link_5_l" type="capsule" size="0.032" fromto="0 0 0 -0.027 0 0.10039"/>
                <!-- joint 5: xyz (-0.027 0 0.10039) rpy (pi/2, 0, 0) from link 5;
                     range -88 .. 138 deg; max velocity 6.9813 rad/s -->
                <body name="yumi_link_6_l" pos="-0.027 0 0.10039" quat="0.7071067811865476 0.7071067811865475 0 0">
                  <joint name="yumi_joint_5_l" range="-88 138" damping="0.08"/>
                  <inertial pos="0.0135 0.0145 0" mass="0.606" diaginertia="0.00077 0.00072 0.00069"/>
                  <geom name="yumi_link_6_l" type="capsule" size="0.03" fromto="0 0 0 0.027 0.029 0"/>
                  <!-- joint 6: xyz (0.027 0.029 0) rpy (-pi/2, 0, 0) from link 6;
                       range -229 .. 229 deg; max velocity 6.9813 rad/s -->
                  <body name="yumi_link_7_l" pos="0.027 0.029 0" quat="0.7071067811865476 -0.7071067811865475 0 0">
                    <joint name="yumi_joint_6_l" range="-229 229" damping="0.1"/>
                    <inertial pos="0 0 0.0035" mass="0.072" diaginertia="2.4e-05 2e-05 2e-05"/>
                    <geom name="yumi_link_7_l" type="cylinder" size="0.025 0.0035" pos="0 0 0.0035"/>
                    <!-- flange / gripper base: xyz (0, 0, 0.007) rpy (0, 0, pi) from link 7 -->
                    <body name="yumi_gripper_l" pos="0 0 0.007" quat="0 0 0 1">
                      <inertial pos="0 0 0.04" mass="0.564" diaginertia="0.00101 0.0008 0.0005"/>
                      <geom name="yumi_gripper_l" type="box" pos="0 0 0.045" size="0.035 0.025 0.045"
                            rgba="0.3 0.3 0.32 1"/>
                      <site name="yumi_flange_l" pos="0 0 0" quat="1 0 0 0"/>
                      <site name="yumi_tool_l" pos="0 0 0" quat="1 0 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="yumi_motor_1_l" joint="yumi_joint_1_l" ctrlrange="-30 30"/>
    <motor name="yumi_motor_2_l" joint="yumi_joint_2_l" ctrlrange="-30 30"/>
    <motor name="yumi_motor_7_l" joint="yumi_joint_7_l" ctrlrange="-20 30"/>
    <motor name="yumi_motor_3_l" joint="yumi_joint_3_l" ctrlrange="-10 10"/>
    <motor name="yumi_motor_4_l" joint="yumi_joint_4_l" ctrlrange="-5 5"/>
    <motor name="yumi_motor_5_l" joint="yumi_joint_5_l" ctrlrange="-5 5"/>
    <motor name="yumi_motor_6_l" joint="yumi_joint_6_l" ctrlrange="-5 5"/>
  </actuator>

  <custom>
    <!-- rad/s, chain order j1, j2, j7, j3, j4, j5, j6 -->
    <numeric name="max_joint_velocity" data="3.1416 3.1416 3.1416 3.1416 6.9813 6.9813 6.9813"/>
  </custom>
</mujoco>
