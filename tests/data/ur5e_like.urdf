<?xml version="1.0"?>
<robot name="ur5e_like">
  <link name="base_link"/>
  <link name="link1"><inertial><origin xyz="0 -0.00193 0.13689"/><mass value="3.761"/><inertia ixx="0.0116611" iyy="0.0116611" izz="0.0067698" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/><origin xyz="0 0 0" rpy="0 -0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="150.0" velocity="3.14159"/></joint>
  <link name="link2"><inertial><origin xyz="-0.2125 0 0.11336"/><mass value="8.058"/><inertia ixx="0.0145044" iyy="0.128542" izz="0.128542" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0.1625" rpy="1.57079633 -0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="150.0" velocity="3.14159"/></joint>
  <link name="link3"><inertial><origin xyz="-0.2422 0 0.0265"/><mass value="2.846"/><inertia ixx="0.0035575" iyy="0.0382599" izz="0.0382599" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="-0.425 0 0" rpy="0 -0 0"/><axis xyz="0 0 1"/><limit lower="-3.14159" upper="3.14159" effort="150.0" velocity="3.14159"/></joint>
  <link name="link4"><inertial><origin xyz="0 -0.01634 0.1315"/><mass value="1.37"/><inertia ixx="0.00257661" iyy="0.00257661" izz="0.001096" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="-0.3922 0 0" rpy="0 -0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="28.0" velocity="3.14159"/></joint>
  <link name="link5"><inertial><origin xyz="0 0.01634 0.0979"/><mass value="1.3"/><inertia ixx="0.00159684" iyy="0.00159684" izz="0.00104" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0 0 0.1333" rpy="1.57079633 -0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="28.0" velocity="3.14159"/></joint>
  <link name="link6"><inertial><origin xyz="0 0 0.098441"/><mass value="0.365"/><inertia ixx="0.000447738" iyy="0.000447738" izz="0.000292" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 0.0997" rpy="-1.57079633 -0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="28.0" velocity="3.14159"/></joint>
  <link name="tool0"/>
  <joint name="flange" type="fixed"><parent link="link6"/><child link="tool0"/><origin xyz="0 0 0.0996" rpy="0 -0 0"/></joint>
</robot>
