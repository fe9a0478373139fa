<?xml version="1.0"?>
<robot name="gen3_like">
  <link name="base_link"/>
  <link name="link1"><inertial><origin xyz="0 0 -0.1424"/><mass value="1.377"/><inertia ixx="0.0101681" iyy="0.0101681" izz="0.00172125" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/><origin xyz="0 0 0" rpy="3.14159265 -0 0"/><axis xyz="0 0 1"/><limit lower="-3.14159" upper="3.14159" effort="39.0" velocity="1.39"/></joint>
  <link name="link2"><inertial><origin xyz="0 0 -0.0059"/><mass value="1.164"/><inertia ixx="0.000831775" iyy="0.000831775" izz="0.00117855" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 -0.2848" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-2.24" upper="2.24" effort="39.0" velocity="1.39"/></joint>
  <link name="link3"><inertial><origin xyz="0 0 -0.2104"/><mass value="1.164"/><inertia ixx="0.0177653" iyy="0.0177653" izz="0.00117855" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0 0 -0.0118" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-3.14159" upper="3.14159" effort="39.0" velocity="1.39"/></joint>
  <link name="link4"><inertial><origin xyz="0 0 -0.0064"/><mass value="0.93"/><inertia ixx="0.00056575" iyy="0.00056575" izz="0.000744" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="0 0 -0.4208" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-2.57" upper="2.57" effort="39.0" velocity="1.39"/></joint>
  <link name="link5"><inertial><origin xyz="0 0 -0.15715"/><mass value="0.678"/><inertia ixx="0.00578896" iyy="0.00578896" izz="0.000415275" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0 0 -0.0128" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-3.14159" upper="3.14159" effort="9.0" velocity="1.22"/></joint>
  <link name="link6"><inertial><origin xyz="0 0 0"/><mass value="0.678"/><inertia ixx="0.000348888" iyy="0.000348888" izz="0.000415275" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 -0.3143" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-2.09" upper="2.09" effort="9.0" velocity="1.22"/></joint>
  <link name="link7"><inertial><origin xyz="0 0 -0.0837"/><mass value="0.5"/><inertia ixx="0.00132074" iyy="0.00132074" izz="0.00030625" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/><origin xyz="0 0 0" rpy="-1.57079633 -1.2246468e-16 3.14159265"/><axis xyz="0 0 1"/><limit lower="-3.14159" upper="3.14159" effort="9.0" velocity="1.22"/></joint>
  <link name="tool0"/>
  <joint name="flange" type="fixed"><parent link="link7"/><child link="tool0"/><origin xyz="0 0 -0.1674" rpy="3.14159265 -0 0"/></joint>
</robot>
