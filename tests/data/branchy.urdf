<?xml version="1.0"?>
<!-- A deliberately awkward test robot: world link, fixed joints carrying mass,
     unaligned and non-unit axes, a prismatic and a continuous joint, and a
     branch (two chains from one link). Not a real robot. -->
<robot name="branchy">
  <link name="world"/>
  <joint name="mount" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0.01 -0.02 0.03" rpy="0.0 0.0 0.3"/>
  </joint>
  <link name="base">
    <inertial><origin xyz="0.01 0.0 0.05" rpy="0.1 0 0"/><mass value="3.0"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.021" iyz="0" izz="0.03"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.08" length="0.1"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.12" rpy="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="3"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0.0 0.02 0.05" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0.0005" ixz="0.0002" iyy="0.012" iyz="0.0001" izz="0.008"/></inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.1 0.1" rpy="-1.2 0.4 0.1"/><axis xyz="1 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="3"/>
  </joint>
  <link name="l2">
    <inertial><origin xyz="0.2 0.0 0.01" rpy="0 0.2 0"/><mass value="3.5"/>
      <inertia ixx="0.005" ixy="0" ixz="0.0003" iyy="0.05" iyz="0" izz="0.049"/></inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="1 0 0.2"/>
    <limit lower="-0.2" upper="0.2" effort="100" velocity="1"/>
  </joint>
  <link name="l3">
    <inertial><origin xyz="0.05 0.01 0" rpy="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.0031"/></inertial>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="l3"/><child link="tool"/>
    <origin xyz="0.1 0 0.02" rpy="0.3 0.2 0.1"/>
  </joint>
  <link name="tool">
    <inertial><origin xyz="0 0 0.03" rpy="0 0 0"/><mass value="0.7"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/></inertial>
    <collision><geometry><mesh filename="package://branchy/tool.stl"/></geometry></collision>
  </link>
  <joint name="spin" type="continuous">
    <parent link="tool"/><child link="wheel"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="wheel">
    <inertial><origin xyz="0 0.01 0" rpy="0 0 0"/><mass value="0.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0007" iyz="0" izz="0.0004"/></inertial>
  </link>
  <!-- the branch: a second arm on l1 -->
  <joint name="b1" type="revolute">
    <parent link="l1"/><child link="side"/>
    <origin xyz="0 -0.1 0.08" rpy="0.5 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-2" upper="2" effort="100" velocity="3"/>
  </joint>
  <link name="side">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.1"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial>
  </link>
</robot>
