<?xml version="1.0"?>
<!--
  turnpath-hil differential-drive robot, TurtleBot3-Burger class.
  One source of truth: wheel radius, wheel separation and footprint radius are read from this
  file by every part (turnpath_hil/robot_model.py). Masses and inertias: docs/robot.md.
  Frames: base_link at the wheel axle midpoint (point P of the seed paper's Fig. 1), x forward,
  z up. The mass centre C sits d = 0.02 m behind the axle (seed §2, parameter d).
-->
<robot name="diffbot">
  <link name="base_link">
    <inertial>
      <origin xyz="-0.02 0 0.06" rpy="0 0 0"/>
      <!-- m_c (chassis without wheels and motors); m_t = m_c + 2 m_w = 1.0 kg like a TurtleBot3 Burger -->
      <mass value="0.8"/>
      <!-- I_c about z: solid cylinder r=0.1, h=0.08: m r^2 / 2; about x, y: m (3 r^2 + h^2) / 12 -->
      <inertia ixx="0.002427" ixy="0" ixz="0" iyy="0.002427" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.08"/></geometry>
      <material name="body"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.08"/></geometry>
    </collision>
  </link>

  <link name="left_wheel">
    <contact>
      <!-- rubber tyre: PyBullet multiplies the two bodies' coefficients (floor: 1.0) -->
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
      <!-- a slightly compliant tyre (0.05 mm sag) -->
      <stiffness value="100000"/>
      <damping value="1000"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <mass value="0.1"/>
      <!-- m_w: wheel + motor assembly. I_w about the axle (inertial z here): m r^2 / 2;
           I_m about a diameter (the vertical axis): m (3 r^2 + w^2) / 12 -->
      <inertia ixx="0.0000299" ixy="0" ixz="0" iyy="0.0000299" iyz="0" izz="0.00005445"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="wheel"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <!-- Collision as a sphere of the tyre radius: it touches the floor at one point on the wheel's
         mid-plane, so the effective track is exactly the joint separation. Bullet's cylinder
         touches at its rim edges instead, and the contact wanders between them: measured here,
         the cylinder made wheel odometry drift 0.5% in yaw on the spot and 0.7% on arcs; the
         sphere 0.02% and 0.06% (docs/robot.md). The visual stays a cylinder. -->
    <collision>
      <geometry><sphere radius="0.033"/></geometry>
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.08 0.033" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="1.5" velocity="10.0"/>
  </joint>

  <link name="right_wheel">
    <contact>
      <!-- rubber tyre: PyBullet multiplies the two bodies' coefficients (floor: 1.0) -->
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
      <!-- a slightly compliant tyre (0.05 mm sag) -->
      <stiffness value="100000"/>
      <damping value="1000"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0000299" ixy="0" ixz="0" iyy="0.0000299" iyz="0" izz="0.00005445"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="wheel"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <!-- Collision as a sphere of the tyre radius: it touches the floor at one point on the wheel's
         mid-plane, so the effective track is exactly the joint separation. Bullet's cylinder
         touches at its rim edges instead, and the contact wanders between them: measured here,
         the cylinder made wheel odometry drift 0.5% in yaw on the spot and 0.7% on arcs; the
         sphere 0.02% and 0.06% (docs/robot.md). The visual stays a cylinder. -->
    <collision>
      <geometry><sphere radius="0.033"/></geometry>
    </collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.08 0.033" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="1.5" velocity="10.0"/>
  </joint>

  <link name="caster">
    <contact>
      <!-- a ball caster rolls, so it barely resists sliding in any direction -->
      <lateral_friction value="0.01"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="0.0000008" ixy="0" ixz="0" iyy="0.0000008" iyz="0" izz="0.0000008"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.01"/></geometry>
    </visual>
    <collision>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster"/>
    <origin xyz="-0.08 0 0.01" rpy="0 0 0"/>
  </joint>
</robot>
