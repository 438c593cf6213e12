<?xml version="1.0"?>
<!--
  Soft Bubble parallel gripper: two bubble fingers, a wrist F/T sensor, two PicoFlexx ToF cameras.

  Frames (docs/formats.md, crates/scene/src/gripper.rs):
  - grasp_frame: x along the grasp axis (left membrane to right one), y-z the grasp plane, z from
    palm to fingertips.
  - left/right_bubble_footprint: centre of the bubble's elliptical footprint on the finger plate,
    z along the membrane's outward normal (towards the other finger), x along grasp z.
  - pico_flexx_*_optical_frame: camera optical frames (z forward, x along image columns), on the
    footprint's -z axis, axes parallel to the footprint frame.
  The finger joints move each footprint along its +z; for a commanded grasp width w the joint
  position is -0.5 * apex_gap_per_width * w (membrane:gripper), so at w = 0 the apexes are
  2 * (0.034 - apex_height) = 18 mm apart.
-->
<robot name="soft_bubble_gripper" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:gripper finger_joint="left_finger_joint" apex_gap_per_width="-0.7"/>
  <membrane:bubble semi_axis_long="0.040" semi_axis_short="0.030" apex_height="0.025"/>

  <material name="aluminium"><color rgba="0.75 0.75 0.78 1"/></material>
  <material name="latex"><color rgba="0.85 0.55 0.35 0.8"/></material>

  <link name="gripper_base">
    <visual>
      <origin xyz="0 0 0.005"/>
      <geometry><cylinder radius="0.0315" length="0.01"/></geometry>
      <material name="aluminium"/>
    </visual>
  </link>

  <link name="ft_sensor">
    <visual>
      <origin xyz="0 0 0.0"/>
      <geometry><cylinder radius="0.0375" length="0.0333"/></geometry>
      <material name="aluminium"/>
    </visual>
  </link>

  <link name="grasp_frame">
    <inertial>
      <origin xyz="0 0 -0.07"/>
      <mass value="1.2"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.16 0.06 0.05"/></geometry>
      <material name="aluminium"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.16 0.06 0.05"/></geometry>
    </collision>
  </link>

  <link name="left_bubble_footprint">
    <visual>
      <origin xyz="0 0 -0.004"/>
      <geometry><box size="0.09 0.07 0.008"/></geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://membrane/meshes/bubble_rest.stl"/></geometry>
      <material name="latex"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.004"/>
      <geometry><box size="0.09 0.07 0.008"/></geometry>
    </collision>
  </link>

  <link name="right_bubble_footprint">
    <visual>
      <origin xyz="0 0 -0.004"/>
      <geometry><box size="0.09 0.07 0.008"/></geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <geometry><mesh filename="package://membrane/meshes/bubble_rest.stl"/></geometry>
      <material name="latex"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.004"/>
      <geometry><box size="0.09 0.07 0.008"/></geometry>
    </collision>
  </link>

  <link name="pico_flexx_left_optical_frame"/>
  <link name="pico_flexx_right_optical_frame"/>

  <!-- The F/T sensor sits on the flange; the grasp frame is 0.12 m beyond it. -->
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="gripper_base"/>
    <child link="ft_sensor"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>

  <joint name="grasp_frame_joint" type="fixed">
    <parent link="ft_sensor"/>
    <child link="grasp_frame"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>

  <!-- Left footprint: z = grasp +x, x = grasp +z (rpy: pitch -90 deg then yaw 180 deg). -->
  <joint name="left_finger_joint" type="prismatic">
    <parent link="grasp_frame"/>
    <child link="left_bubble_footprint"/>
    <origin xyz="-0.034 0 0" rpy="0 -1.5707963267948966 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.02" upper="0.03" effort="100" velocity="0.1"/>
  </joint>

  <!-- Right footprint: z = grasp -x, x = grasp +z (rpy: pitch -90 deg). -->
  <joint name="right_finger_joint" type="prismatic">
    <parent link="grasp_frame"/>
    <child link="right_bubble_footprint"/>
    <origin xyz="0.034 0 0" rpy="0 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.02" upper="0.03" effort="100" velocity="0.1"/>
    <mimic joint="left_finger_joint" multiplier="1" offset="0"/>
  </joint>

  <!-- Cameras 80 mm behind the finger plates, looking at the membrane from inside. -->
  <joint name="pico_flexx_left_joint" type="fixed">
    <parent link="left_bubble_footprint"/>
    <child link="pico_flexx_left_optical_frame"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>

  <joint name="pico_flexx_right_joint" type="fixed">
    <parent link="right_bubble_footprint"/>
    <child link="pico_flexx_right_optical_frame"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
</robot>
