<?xml version="1.0"?>
<!--
  A thin, heavy pivoting tool from outside the catalogue: a steel bar, 8 mm diameter, 200 mm
  long (7850 kg/m^3: 79 g). Tool frame: origin on the axis at mid-length, z towards the
  working end, x along the grasp axis (docs/formats.md).
-->
<robot name="steel_bar_8mm" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:tool kind="pivot" split="test" friction_membrane="0.4" friction_environment="0.3"
                 length="0.2" grasp_radius="0.004"/>
  <link name="steel_bar_8mm">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.079"/>
      <inertia ixx="2.636e-4" ixy="0" ixz="0" iyy="2.636e-4" iyz="0" izz="6.32e-7"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><cylinder radius="0.004" length="0.2"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0"/>
      <geometry><cylinder radius="0.004" length="0.2"/></geometry>
    </collision>
  </link>
</robot>
