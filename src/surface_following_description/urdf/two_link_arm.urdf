<?xml version="1.0"?>
<!--
  Two-link horizontal direct-drive arm of the surface-following experiment (paper Sec. 4.1,
  Fig. 1-2), top view: both joint axes are +z, gravity is -z, so gravity gives no joint torque.

  This file is the single source of truth of the arm's TRUE parameters: the simulator loads it
  and surface_following_core.urdf.arm_from_urdf() derives the planar model (l1, l2, beta) from
  it. The paper gives no lengths or masses; every number below is a plausible choice for an
  arm of this size built around NSK Megatorque motors, NOT a value from the paper, except the
  joint limits.

  From the paper (Sec. 4.1):
    joint1 effort 245 N*m (base motor), joint2 effort 40 N*m (elbow motor),
    velocity 3 rev/s = 18.85 rad/s on both joints.
  Plausible choices (not from the paper):
    joint1 at 0.25 m above base_link: height of the base motor housing.
    joint limits: joint1 +-3.0 rad (cable wrap), joint2 +-2.6 rad (link 2 would hit the elbow
      motor housing beyond about 150 deg).
    link1: l1 = 0.40 m (joint 1 to joint 2). Mass 9.0 kg = 2.0 kg aluminium beam (COM at
      0.20 m) + 7.0 kg elbow motor (COM at 0.40 m) -> COM 0.356 m from joint 1,
      Izz about the COM 0.109 kg m^2 (beam m L^2/12 + motor as a 0.075 m radius cylinder,
      both moved to the common COM).
    link2: 2.0 kg aluminium beam with the elbow hub, COM 0.17 m from joint 2,
      Izz 0.024 kg m^2.
    ft_sensor_link: 0.3 kg six-axis F/T sensor with adapter plates, a cylinder of radius
      0.0375 m and height 0.033 m (an ATI Gamma-sized sensor), mounted under the end of link 2
      with its centre at x = 0.35 m, z = -0.035 m in the link2 frame; frame axes aligned with
      link2 (z up, x along link 2). The sensor frame is the ft_sensor_link frame: its origin is
      the sensor centre, which is also its COM.
    tool_link: 0.5 kg probe hanging straight down from the sensor: a flange and a rod ending in
      the tip sphere. The tool_link frame IS the centre of the tip sphere (radius 0.01 m), 0.115 m
      below the sensor centre, so joint 2 to tip centre is l2 = 0.35 m in the arm's plane.
      Tool COM 0.07 m above the tip centre and 0.005 m along x (an off-centre clamp), i.e. at
      (0.005, 0, -0.045) m in the sensor frame: its weight gives the sensor a static offset
      Fz = -m g and My = +0.005 m g (the tool-weight offset the sensor DSP removes).
    Out-of-plane inertias: small, nonzero, consistent with the shapes above (they do not
      enter the planar dynamics).

  Geometry: the tip centre lies 0.15 m below the links' plane, at z = 0.10 m in base_link. Only
  the tip sphere has a collision shape, so only the tip can touch the wall.

  Simulator notes: load with useFixedBase=True and flags=URDF_USE_INERTIA_FROM_FILE (without
  the flag pybullet recomputes inertias from collision shapes and the true dynamics would not
  match this file). ft_sensor_joint is the fixed joint on which the simulator enables
  enableJointForceTorqueSensor; the load it carries is ft_sensor_link + tool_link. pybullet
  reports that joint's wrench (the one link 2 applies on ft_sensor_link) in the frame of
  ft_sensor_link's <inertial> origin; that origin is kept at the link frame origin (the sensor
  centre) so the reading is in the sensor frame. Do not move it.
-->
<robot name="two_link_arm">
  <material name="dark_grey">
    <color rgba="0.25 0.25 0.28 1.0"/>
  </material>
  <material name="aluminium">
    <color rgba="0.75 0.77 0.80 1.0"/>
  </material>
  <material name="sensor_blue">
    <color rgba="0.15 0.35 0.75 1.0"/>
  </material>
  <material name="tool_orange">
    <color rgba="0.95 0.55 0.10 1.0"/>
  </material>

  <!-- Base motor housing (245 N*m Megatorque), fixed to the world. Its <inertial> origin is
       at the link origin on purpose: pybullet's resetBasePositionAndOrientation works on the
       base's inertial frame, so this keeps that frame equal to base_link. The base is fixed,
       so its COM has no effect. -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="28.0"/>
      <inertia ixx="0.194" ixy="0" ixz="0" iyy="0.194" iyz="0" izz="0.202"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.12" length="0.20"/>
      </geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="245.0" velocity="18.85"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Link 1: aluminium beam plus the elbow motor at its far end. -->
  <link name="link1">
    <inertial>
      <origin xyz="0.356 0 0" rpy="0 0 0"/>
      <mass value="9.0"/>
      <inertia ixx="0.015" ixy="0" ixz="0" iyy="0.105" iyz="0" izz="0.109"/>
    </inertial>
    <visual>
      <origin xyz="0.20 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.40 0.06 0.04"/>
      </geometry>
      <material name="aluminium"/>
    </visual>
    <visual>
      <origin xyz="0.40 0 -0.05" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.075" length="0.10"/>
      </geometry>
      <material name="dark_grey"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="40.0" velocity="18.85"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Link 2: aluminium beam from the elbow to the sensor mount. -->
  <link name="link2">
    <inertial>
      <origin xyz="0.17 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0232" iyz="0" izz="0.024"/>
    </inertial>
    <visual>
      <origin xyz="0.18 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.36 0.05 0.03"/>
      </geometry>
      <material name="aluminium"/>
    </visual>
  </link>

  <!-- Six-axis F/T sensor; the simulator enables pybullet's joint F/T sensor here. -->
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="link2"/>
    <child link="ft_sensor_link"/>
    <origin xyz="0.35 0 -0.035" rpy="0 0 0"/>
  </joint>

  <link name="ft_sensor_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="1.33e-4" ixy="0" ixz="0" iyy="1.33e-4" iyz="0" izz="2.11e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.0375" length="0.033"/>
      </geometry>
      <material name="sensor_blue"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="ft_sensor_link"/>
    <child link="tool_link"/>
    <origin xyz="0 0 -0.115" rpy="0 0 0"/>
  </joint>

  <!-- Probe tool; its frame is the centre of the tip sphere. -->
  <link name="tool_link">
    <inertial>
      <origin xyz="0.005 0 0.07" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="6.0e-4" ixy="0" ixz="0" iyy="6.0e-4" iyz="0" izz="1.2e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0915" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.03" length="0.014"/>
      </geometry>
      <material name="tool_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.0445" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.008" length="0.081"/>
      </geometry>
      <material name="tool_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.01"/>
      </geometry>
      <material name="tool_orange"/>
    </visual>
    <collision name="tip">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.01"/>
      </geometry>
    </collision>
  </link>
</robot>
