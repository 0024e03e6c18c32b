<?xml version="1.0" encoding="utf-8"?>
<!--
  A UR10 (Universal Robots, CB3 series) written for casroll's examples from published data,
  not copied from a description package.

  Kinematics: Universal Robots' DH parameters for the UR10 (standard DH, theta_i = q_i):
    d1 = 0.1273, a2 = -0.612, a3 = -0.5723, d4 = 0.163941, d5 = 0.1157, d6 = 0.0922 m,
    alpha = pi/2, 0, 0, pi/2, -pi/2, 0.
  Each joint's <origin> is the previous row's Tx(a) Rx(alpha) followed by this row's Tz(d),
  so FK(base_link -> tool0) equals the DH product T1 ... T6 exactly (tool0 = DH frame 6,
  its z the flange normal). Note: this base_link is the DH base frame; the ROS
  ur_description base_link is that frame turned by pi about z.

  Masses [kg] and centres of mass [m] (in the DH frame of each link): Universal Robots'
  published values for the UR10: 7.1 (0.021, 0, 0.027), 12.7 (0.38, 0, 0.158),
  4.27 (0.24, 0, 0.068), 2.0 (0, 0.007, 0.018), 2.0 (0, 0.007, 0.018), 0.365 (0, 0, -0.026).
  The inertial <origin> is that centre of mass in the link frame, with rpy = (alpha_i, 0, 0)
  so that the tensor below is written in the DH frame's axes.

  Inertias: NOT the manufacturer's (Universal Robots does not publish tensors). Each link is
  a uniform solid cylinder about its centre of mass (the approximation ROS ur_description
  uses), radius / length / axis in the DH frame:
    shoulder_link: r = 0.075, l = 0.178, along z
    upper_arm_link: r = 0.075, l = 0.612, along x
    forearm_link: r = 0.06, l = 0.5723, along x
    wrist_1_link: r = 0.045, l = 0.12, along z
    wrist_2_link: r = 0.045, l = 0.12, along z
    wrist_3_link: r = 0.045, l = 0.045, along z
  Limits: +-2 pi (the elbow +-pi), efforts 330, 330, 150, 56, 56, 56 N m and speeds
  2.16, 2.16, 3.15, 3.2, 3.2, 3.2 rad/s (the UR10's rated joint torques and speeds).
  The base (4 kg) is fixed in the world; its mass only enters the potential's constant.
-->
<robot name="ur10_dh">
  <link name="base_link">
    <inertial>
      <mass value="4.0"/>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <inertia ixx="0.0061063333333333325" ixy="0" ixz="0" iyy="0.0061063333333333325" iyz="0" izz="0.01125"/>
    </inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0.0 0.0 0.1273" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330.0" velocity="2.16"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <mass value="7.1"/>
      <origin xyz="0.021 -0.027 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <inertia ixx="0.02873074166666666" ixy="0" ixz="0" iyy="0.02873074166666666" iyz="0" izz="0.019968749999999997"/>
    </inertial>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330.0" velocity="2.16"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <mass value="12.7"/>
      <origin xyz="-0.23199999999999998 0.0 0.158" rpy="0.0 0.0 0.0"/>
      <inertia ixx="0.035718749999999994" ixy="0" ixz="0" iyy="0.41425177499999993" iyz="0" izz="0.41425177499999993"/>
    </inertial>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.612 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.15"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <mass value="4.27"/>
      <origin xyz="-0.33230000000000004 0.0 0.068" rpy="0.0 0.0 0.0"/>
      <inertia ixx="0.007685999999999999" ixy="0" ixz="0" iyy="0.12038812735833332" iyz="0" izz="0.12038812735833332"/>
    </inertial>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.5723 0.0 0.163941" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <mass value="2.0"/>
      <origin xyz="0.0 -0.018 0.007000000000000001" rpy="1.5707963267948966 0.0 0.0"/>
      <inertia ixx="0.0034125" ixy="0" ixz="0" iyy="0.0034125" iyz="0" izz="0.002025"/>
    </inertial>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0.0 -0.1157 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <mass value="2.0"/>
      <origin xyz="0.0 0.018 -0.006999999999999999" rpy="-1.5707963267948966 0.0 0.0"/>
      <inertia ixx="0.0034125" ixy="0" ixz="0" iyy="0.0034125" iyz="0" izz="0.002025"/>
    </inertial>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0.0 0.0922 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.2"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <mass value="0.365"/>
      <origin xyz="0.0 0.0 -0.026" rpy="0.0 0.0 0.0"/>
      <inertia ixx="0.000246375" ixy="0" ixz="0" iyy="0.000246375" iyz="0" izz="0.00036956249999999994"/>
    </inertial>
  </link>
  <!-- the flange: DH frame 6 (a6 = 0, alpha6 = 0) -->
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
