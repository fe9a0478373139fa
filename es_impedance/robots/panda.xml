<?xml version="1.0"?>
<!--
  Franka Emika Panda: 7 revolute joints panda_joint1 .. panda_joint7, tool frame at the flange.

  Our own model, written for es_impedance from published numbers; no third-party model
  file was copied. One file feeds MuJoCo (mujoco.MjModel.from_xml_path) and Pinocchio
  (pin.buildModelFromMJCF); load it with es_impedance.load_robot("panda") (tool at the
  flange) or load_robot("panda_hand") (tool at the standard hand's fingertip centre point).

  Sources.
  * Kinematics: Franka Emika's modified Denavit-Hartenberg parameters (Craig convention)
    and joint position / speed / torque limits, as documented by Franka ("Robot and
    interface specifications", frankaemika.github.io/docs/control_parameters.html), copied
    into the project's reference sheet shared/reference/panda.md.
  * Inertial parameters: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
    "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of Feasible
    Parameters Using Penalty-Based Optimization", IEEE Robotics and Automation Letters
    4(4):4147-4154, 2019: the identified, physically feasible link masses, centres of mass
    and barycentric inertia tensors of links 1..7 (tables VIII and IX of the paper's
    supplementary material, also listed in the authors' public repository
    github.com/marcocognetti/FrankaEmikaPandaDynModel). Each link's numbers are expressed
    in that link's modified-DH frame (the body frame here); the inertia tensor is about
    the centre of mass with axes parallel to the link frame, which is what MJCF
    fullinertia="Ixx Iyy Izz Ixy Ixz Iyz" means.
  * Armature (reflected rotor inertia, kg m^2): the values Franka reports for the FR3
    (0.6057 axes 1-2, 0.4625 axes 3-4, 0.2055 axes 5-7), used for the Panda in the absence
    of published Panda values.
  * Friction: the identified model of Gaz et al. also has nonlinear joint friction. It is
    left out (joint damping 0): the controller is friction-agnostic and its joint damping
    D_q dissipates the null space; a real arm's friction only adds dissipation.

  Frames (modified DH). Frame i from frame i-1 is Rot_x(alpha_{i-1}) Trans_x(a_{i-1})
  Rot_z(theta_i) Trans_z(d_i); Rot_z and Trans_z commute, so body i sits at
  pos = (a_{i-1}, -d_i sin(alpha_{i-1}), d_i cos(alpha_{i-1})), quat = Rot_x(alpha_{i-1})
  = (cos(alpha/2), sin(alpha/2), 0, 0) relative to body i-1, and joint i turns about the
  body's local z axis at its origin. The flange is d = 0.107 m along z of frame 7.
  tests/test_panda.py recomputes every joint axis and origin from the DH table.

  Root. The arm hangs from an identity-pose, jointless root body "panda_link0" (the base
  frame at the world origin): Pinocchio 4.1.0's MJCF parser drops the pose of a first
  jointless body, so the root keeps the identity. Link 0 is welded to the world, so its
  mass never enters the arm dynamics; its inertial (3 kg) is a placeholder, needed only
  because inertiafromgeom="false" requires one.

  Geometry. Simple capsules roughly enclosing each link (collision and display); they do
  not affect the dynamics (inertiafromgeom="false"). Robot geoms have contype 1,
  conaffinity 0: the arm never collides with itself but collides with default scene geoms.

  Joints: ranges in rad; speed limits (rad/s) have no MJCF attribute and are stored in
  <custom><numeric name="max_joint_velocity">. Actuators: one direct torque motor per
  joint (gear 1), ctrlrange = Franka's torque limits (N m).
-->
<mujoco model="panda">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true" damping="0"/>
    <geom contype="1" conaffinity="0" condim="3" friction="0.8 0.005 0.0001" rgba="0.92 0.92 0.94 1"/>
    <motor gear="1" ctrllimited="true"/>
    <site size="0.01" group="3"/>
  </default>

  <worldbody>
    <light name="top" pos="0 0 2.0" dir="0 0 -1"/>
    <body name="panda_link0" pos="0 0 0" quat="1 0 0 0">
      <inertial pos="-0.04 0 0.06" mass="3" diaginertia="0.01 0.01 0.01"/>
      <geom name="panda_link0" type="capsule" size="0.07" fromto="-0.04 0 0.03 0 0 0.14" rgba="0.3 0.3 0.32 1"/>
      <!-- joint 1: a0 = 0, d1 = 0.333, alpha0 = 0; range +-2.8973 rad, 2.1750 rad/s, 87 N m -->
      <body name="panda_link1" pos="0 0 0.333" quat="1 0 0 0">
        <joint name="panda_joint1" range="-2.8973 2.8973" armature="0.6057"/>
        <inertial pos="0.003875 0.002081 0" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom name="panda_link1" type="capsule" size="0.06" fromto="0 0 -0.19 0 0 -0.03"/>
        <!-- joint 2: a1 = 0, d2 = 0, alpha1 = -pi/2; range +-1.7628 rad, 2.1750 rad/s, 87 N m -->
        <body name="panda_link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865475 0 0">
          <joint name="panda_joint2" range="-1.7628 1.7628" armature="0.6057"/>
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom name="panda_link2" type="capsule" size="0.06" fromto="0 0 0 0 -0.22 0"/>
          <!-- joint 3: a2 = 0, d3 = 0.316, alpha2 = pi/2; range +-2.8973 rad, 2.1750 rad/s, 87 N m -->
          <body name="panda_link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865475 0 0">
            <joint name="panda_joint3" range="-2.8973 2.8973" armature="0.4625"/>
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom name="panda_link3" type="capsule" size="0.055" fromto="0 0 -0.1 0.0825 0 0"/>
            <!-- joint 4: a3 = 0.0825, d4 = 0, alpha3 = pi/2; range -3.0718 .. -0.0698 rad, 2.1750 rad/s, 87 N m -->
            <body name="panda_link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865475 0 0">
              <joint name="panda_joint4" range="-3.0718 -0.0698" armature="0.4625"/>
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom name="panda_link4" type="capsule" size="0.055" fromto="0 0 0 -0.0825 0.12 0"/>
              <!-- joint 5: a4 = -0.0825, d5 = 0.384, alpha4 = -pi/2; range +-2.8973 rad, 2.6100 rad/s, 12 N m -->
              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865475 0 0">
                <joint name="panda_joint5" range="-2.8973 2.8973" armature="0.2055"/>
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom name="panda_link5" type="capsule" size="0.05" fromto="0 0 -0.24 0 0 -0.06"/>
                <!-- joint 6: a5 = 0, d6 = 0, alpha5 = pi/2; range -0.0175 .. 3.7525 rad, 2.6100 rad/s, 12 N m -->
                <body name="panda_link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865475 0 0">
                  <joint name="panda_joint6" range="-0.0175 3.7525" armature="0.2055"/>
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom name="panda_link6" type="capsule" size="0.05" fromto="0 0 0 0.088 0 0"/>
                  <!-- joint 7: a6 = 0.088, d7 = 0, alpha6 = pi/2; range +-2.8973 rad, 2.6100 rad/s, 12 N m -->
                  <body name="panda_link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865475 0 0">
                    <joint name="panda_joint7" range="-2.8973 2.8973" armature="0.2055"/>
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom name="panda_link7" type="capsule" size="0.045" fromto="0 0 0.03 0 0 0.09"/>
                    <geom name="panda_flange" type="cylinder" size="0.04 0.0085" pos="0 0 0.0985"
                          rgba="0.3 0.3 0.32 1"/>
                    <!-- flange: d = 0.107 m along z of frame 7, theta = 0 -->
                    <site name="panda_flange" pos="0 0 0.107" quat="1 0 0 0"/>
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
    <motor name="panda_motor1" joint="panda_joint1" ctrlrange="-87 87"/>
    <motor name="panda_motor2" joint="panda_joint2" ctrlrange="-87 87"/>
    <motor name="panda_motor3" joint="panda_joint3" ctrlrange="-87 87"/>
    <motor name="panda_motor4" joint="panda_joint4" ctrlrange="-87 87"/>
    <motor name="panda_motor5" joint="panda_joint5" ctrlrange="-12 12"/>
    <motor name="panda_motor6" joint="panda_joint6" ctrlrange="-12 12"/>
    <motor name="panda_motor7" joint="panda_joint7" ctrlrange="-12 12"/>
  </actuator>

  <custom>
    <!-- rad/s, joints 1..7 -->
    <numeric name="max_joint_velocity" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/>
  </custom>
</mujoco>
