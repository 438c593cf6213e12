<?xml version="1.0"?>
<!--
  The drawing whiteboard, 0.86 x 0.56 m, lying flat. The world frame is the root link: the board's
  top face (the drawing plane) is the plane z = 0, centred on the origin, long side along x.
  membrane:surface names the link whose first collision box carries the plane (its +z face).
-->
<robot name="whiteboard" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:surface link="whiteboard" friction="0.30"/>

  <material name="white"><color rgba="0.97 0.97 0.97 1"/></material>

  <link name="world"/>

  <link name="whiteboard">
    <inertial>
      <mass value="2.5"/>
      <inertia ixx="0.065" ixy="0" ixz="0" iyy="0.154" iyz="0" izz="0.219"/>
    </inertial>
    <visual>
      <geometry><box size="0.86 0.56 0.012"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <geometry><box size="0.86 0.56 0.012"/></geometry>
    </collision>
  </link>

  <joint name="world_to_whiteboard" type="fixed">
    <parent link="world"/>
    <child link="whiteboard"/>
    <origin xyz="0 0 -0.006" rpy="0 0 0"/>
  </joint>
</robot>
