<?xml version="1.0"?>
<!--
  Hummingbird-class quadrotor ("+" configuration), values from the RotorS simulator's
  published model (ethz-asl/rotors_simulator, rotors_description/urdf/hummingbird.xacro):
  mass 0.68 kg, inertia diag(0.007, 0.007, 0.012) kg m^2, arm length 0.17 m,
  motor constant 8.54858e-06 N/(rad/s)^2 at 838 rad/s max => 6.0 N per rotor,
  moment constant 0.016 m.

  Conventions read by npe_control (src/core/vehicle.cpp):
  - base_link's <inertial> is the whole vehicle (rotors included).
  - rotor_0 .. rotor_3 are children of continuous joints rotor_N_joint on base_link; the
    joint origin is the rotor centre, the joint axis +z means the rotor spins
    counter-clockwise seen from above, -z clockwise.
  - <limit effort> of a rotor joint is the rotor's maximum thrust [N];
    <dynamics friction> is the drag-moment/thrust ratio kappa [m].
-->
<robot name="hummingbird">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.007" ixy="0" ixz="0" iyy="0.007" iyz="0" izz="0.012"/>
    </inertial>
    <visual>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
    </visual>
    <collision>
      <geometry><box size="0.36 0.36 0.05"/></geometry>
    </collision>
  </link>

  <link name="rotor_0"><visual><geometry><cylinder radius="0.1" length="0.005"/></geometry></visual></link>
  <link name="rotor_1"><visual><geometry><cylinder radius="0.1" length="0.005"/></geometry></visual></link>
  <link name="rotor_2"><visual><geometry><cylinder radius="0.1" length="0.005"/></geometry></visual></link>
  <link name="rotor_3"><visual><geometry><cylinder radius="0.1" length="0.005"/></geometry></visual></link>

  <!-- front (+x), counter-clockwise -->
  <joint name="rotor_0_joint" type="continuous">
    <parent link="base_link"/><child link="rotor_0"/>
    <origin xyz="0.17 0 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="6.0" velocity="838"/>
    <dynamics friction="0.016"/>
  </joint>
  <!-- left (+y), clockwise -->
  <joint name="rotor_1_joint" type="continuous">
    <parent link="base_link"/><child link="rotor_1"/>
    <origin xyz="0 0.17 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit effort="6.0" velocity="838"/>
    <dynamics friction="0.016"/>
  </joint>
  <!-- back (-x), counter-clockwise -->
  <joint name="rotor_2_joint" type="continuous">
    <parent link="base_link"/><child link="rotor_2"/>
    <origin xyz="-0.17 0 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="6.0" velocity="838"/>
    <dynamics friction="0.016"/>
  </joint>
  <!-- right (-y), clockwise -->
  <joint name="rotor_3_joint" type="continuous">
    <parent link="base_link"/><child link="rotor_3"/>
    <origin xyz="0 -0.17 0.01" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit effort="6.0" velocity="838"/>
    <dynamics friction="0.016"/>
  </joint>
</robot>
