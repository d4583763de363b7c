<?xml version="1.0"?>
<!--
  Schunk LWA 4P (Powerball) 6-DOF arm, sample URDF for iacli.

  Written for iacli from the numbers collected in the following public sources
  (no files were copied; values were transcribed):
    - Kinematics (joint origins, axes, position limits):
        ipa320/schunk_modular_robotics @ b2d73bdd,
        schunk_description/urdf/lwa4p/lwa4p.urdf.xacro (macro resolved, name=arm)
    - Dynamics (link masses, COMs, inertias about the COM, in the ipa320 link frames):
        AndreaGiusti/OTFCtrlModRob @ da3c94e, modules DB (init_SchunkModDB.m)
    - Velocity and torque limits:
        SCHUNK LWA 4P assembly and operating manual, document 1344817 (v04.00)

  Notes:
    - Position limits are the ipa320 description values (+-2.947 rad, joint 3 +-2.694 rad);
      the datasheet gives +-170 deg = +-2.967 rad (joint 3 +-155 deg = +-2.705 rad).
    - velocity = 72 deg/s = 1.257 rad/s (datasheet); effort = datasheet maximum torque,
      64 N.m (ERB 145, joints 1-4) and 19 N.m (ERB 115, joints 5-6).
    - arm_6_link includes a 1.4 kg gripper: its mass is 1.5 kg in total.
    - arm_base_link is the fixed root and has no inertial element.
    - No dynamics (friction) elements: friction is given in the iacli configs.
    - No visual/collision geometry.
-->
<robot name="lwa4p">

  <link name="arm_base_link"/>

  <!-- ===== joint 1 ===== -->
  <joint name="arm_1_joint" type="revolute">
    <parent link="arm_base_link"/>
    <child link="arm_1_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-170 deg = +-2.967 rad -->
    <limit lower="-2.947" upper="2.947" velocity="1.257" effort="64"/>
  </joint>

  <link name="arm_1_link">
    <inertial>
      <origin xyz="0 -0.0193 -0.0180" rpy="0 0 0"/>
      <mass value="3.9"/>
      <inertia ixx="0.01531" ixy="0" ixz="0" iyy="0.00973" iyz="-0.00576" izz="0.01158"/>
    </inertial>
  </link>

  <!-- ===== joint 2 ===== -->
  <joint name="arm_2_joint" type="revolute">
    <parent link="arm_1_link"/>
    <child link="arm_2_link"/>
    <origin xyz="0 0 0" rpy="1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-170 deg = +-2.967 rad -->
    <limit lower="-2.947" upper="2.947" velocity="1.257" effort="64"/>
  </joint>

  <link name="arm_2_link">
    <inertial>
      <origin xyz="0 0.1750 0.1145" rpy="0 0 0"/>
      <mass value="1.62"/>
      <inertia ixx="0.02444" ixy="0" ixz="0" iyy="0.01685" iyz="0" izz="0.02473"/>
    </inertial>
  </link>

  <!-- ===== joint 3 ===== -->
  <joint name="arm_3_joint" type="revolute">
    <parent link="arm_2_link"/>
    <child link="arm_3_link"/>
    <origin xyz="0 0.350 0" rpy="0 3.14159 0"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-155 deg = +-2.705 rad -->
    <limit lower="-2.694" upper="2.694" velocity="1.257" effort="64"/>
  </joint>

  <link name="arm_3_link">
    <inertial>
      <origin xyz="0 0.0193 -0.0180" rpy="0 0 0"/>
      <mass value="3.9"/>
      <inertia ixx="0.01531" ixy="0" ixz="0" iyy="0.00973" iyz="0.00576" izz="0.01158"/>
    </inertial>
  </link>

  <!-- ===== joint 4 ===== -->
  <joint name="arm_4_joint" type="revolute">
    <parent link="arm_3_link"/>
    <child link="arm_4_link"/>
    <origin xyz="0 0 0" rpy="-1.5708 3.14159 0"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-170 deg = +-2.967 rad -->
    <limit lower="-2.947" upper="2.947" velocity="1.257" effort="64"/>
  </joint>

  <link name="arm_4_link">
    <inertial>
      <origin xyz="0.0002 -0.0424 0.1761" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.00659" ixy="0" ixz="0" iyy="0.00585" iyz="0.00182" izz="0.00162"/>
    </inertial>
  </link>

  <!-- ===== joint 5 ===== -->
  <joint name="arm_5_joint" type="revolute">
    <parent link="arm_4_link"/>
    <child link="arm_5_link"/>
    <origin xyz="0 0.005263 0.305" rpy="1.5708 0 3.14159"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-170 deg = +-2.967 rad -->
    <limit lower="-2.947" upper="2.947" velocity="1.257" effort="19"/>
  </joint>

  <link name="arm_5_link">
    <inertial>
      <origin xyz="0 0.0118 -0.0120" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.00542" ixy="0" ixz="0" iyy="0.00294" iyz="0.00136" izz="0.00406"/>
    </inertial>
  </link>

  <!-- ===== joint 6 ===== -->
  <joint name="arm_6_joint" type="revolute">
    <parent link="arm_5_link"/>
    <child link="arm_6_link"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- datasheet: +-170 deg = +-2.967 rad -->
    <limit lower="-2.947" upper="2.947" velocity="1.257" effort="19"/>
  </joint>

  <!-- flange module plus a 1.4 kg gripper: 1.5 kg in total -->
  <link name="arm_6_link">
    <inertial>
      <origin xyz="0 0 0.1128" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00186" ixy="0" ixz="0" iyy="0.00176" iyz="0" izz="0.00063"/>
    </inertial>
  </link>

  <!-- ===== flange (tool0) ===== -->
  <joint name="arm_tool0_joint" type="fixed">
    <parent link="arm_6_link"/>
    <child link="arm_tool0"/>
    <origin xyz="0 0 0.084" rpy="0 0 0"/>
  </joint>

  <link name="arm_tool0"/>

</robot>
