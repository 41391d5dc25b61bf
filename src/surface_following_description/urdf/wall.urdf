<?xml version="1.0"?>
<!--
  The constraint fixture of the paper (Sec. 4.1, Fig. 1): a rigid straight wall made of a thick
  aluminium plate held in a vice.

  Local frame of wall_link (base of this body):
    origin  = a point on the contact FACE of the plate, at mid-width and mid-height;
    +x      = the face normal pointing INTO the plate (the convention's n); the face is the
              plane x = 0 and the plate body fills 0 < x < 0.02 m;
    +y      = along the face (the convention's tangent t when the plate is yawed by alpha);
    +z      = up.
  The simulator loads it with useFixedBase=True and sets its pose with
  resetBasePositionAndOrientation(position = a point of the face, orientation = yaw alpha about
  +z), so that local +x = n = (cos alpha, sin alpha). The face is placed one tip radius beyond
  the wall line (docs/conventions.md), at the height of the tool's tip centre (0.10 m above
  the arm's base_link in two_link_arm.urdf).

  Plausible choices (not from the paper, which gives no dimensions): plate 0.02 m thick,
  1.2 m long along the face (longer than the arm's reach chord), 0.20 m high; aluminium,
  2700 kg/m^3 -> 12.96 kg, box inertias m (b^2 + c^2) / 12 about the plate centre moved to the
  face point (parallel axis, 0.01 m). Contact stiffness, damping, restitution and friction are
  set by the simulator (changeDynamics).

  The <inertial> origin is put at the face point, not at the plate's centre, on purpose:
  pybullet's resetBasePositionAndOrientation / getBasePositionAndOrientation work on the
  base's inertial frame, so this makes them work on the frame described above. The body is
  fixed, so where its COM is written has no effect on the simulation.
-->
<robot name="wall">
  <material name="aluminium">
    <color rgba="0.80 0.82 0.85 1.0"/>
  </material>

  <link name="wall_link">
    <!-- Inertial origin at the face point ON PURPOSE (see the header comment). -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="12.96"/>
      <inertia ixx="1.5984" ixy="0" ixz="0" iyy="0.044928" iyz="0" izz="1.556928"/>
    </inertial>
    <visual>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 1.2 0.20"/>
      </geometry>
      <material name="aluminium"/>
    </visual>
    <collision name="plate">
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 1.2 0.20"/>
      </geometry>
    </collision>
  </link>
</robot>
