<?xml version="1.0"?>
<!--
  The pivoting table, a 1.2 x 0.8 m wooden top. The world frame is the root link: the table's top
  face is the plane z = 0, centred on the origin, long side along x.
  membrane:surface names the link whose first collision box carries the plane (its +z face).
-->
<robot name="table" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:surface link="table_top" friction="0.50"/>

  <material name="wood"><color rgba="0.72 0.56 0.38 1"/></material>

  <link name="world"/>

  <link name="table_top">
    <inertial>
      <mass value="20"/>
      <inertia ixx="1.07" ixy="0" ixz="0" iyy="2.40" iyz="0" izz="3.47"/>
    </inertial>
    <visual>
      <geometry><box size="1.2 0.8 0.03"/></geometry>
      <material name="wood"/>
    </visual>
    <collision>
      <geometry><box size="1.2 0.8 0.03"/></geometry>
    </collision>
  </link>

  <joint name="world_to_table" type="fixed">
    <parent link="world"/>
    <child link="table_top"/>
    <origin xyz="0 0 -0.015" rpy="0 0 0"/>
  </joint>
</robot>
