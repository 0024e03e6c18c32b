<?xml version="1.0"?>
<!-- A made-up 7-joint arm for the independent rigid-body check (tests/test_urdf_rnea.py):
     joint origins with non-trivial rpy, axes that are not coordinate axes (some negative),
     a fixed joint with a rotation in the middle of the chain (its link's mass rides on the
     moving link before it), continuous and revolute joints, every link's inertial offset
     and rotated (inertial rpy) with products of inertia, a massless frame, and a fixed
     flange at the tip. Values are arbitrary but physical (SPD, triangle inequality). -->
<robot name="seven_dof_offaxis">
  <link name="base">
    <inertial>
      <origin xyz="0.01 -0.02 0.05" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <link name="l1">
    <inertial>
      <origin xyz="0.012 -0.03 0.11" rpy="0.1 -0.2 0.3"/>
      <mass value="3.7"/>
      <inertia ixx="0.031" ixy="0.0012" ixz="-0.0021" iyy="0.027" iyz="0.0009" izz="0.018"/>
    </inertial>
  </link>
  <link name="l2">
    <inertial>
      <origin xyz="0.2 0.015 -0.02" rpy="-0.4 0.25 0.05"/>
      <mass value="5.1"/>
      <inertia ixx="0.012" ixy="-0.0017" ixz="0.0008" iyy="0.081" iyz="0.0013" izz="0.079"/>
    </inertial>
  </link>
  <link name="l3">
    <inertial>
      <origin xyz="0.015 0.09 0.03" rpy="0.7 0.1 -0.3"/>
      <mass value="2.9"/>
      <inertia ixx="0.022" ixy="0.0015" ixz="0.0011" iyy="0.009" iyz="-0.0014" izz="0.021"/>
    </inertial>
  </link>
  <link name="l3_mount">
    <inertial>
      <origin xyz="-0.02 0.01 0.04" rpy="0.3 0.3 0.3"/>
      <mass value="0.8"/>
      <inertia ixx="0.0021" ixy="0.0002" ixz="-0.0001" iyy="0.0018" iyz="0.0003" izz="0.0012"/>
    </inertial>
  </link>
  <link name="l4">
    <inertial>
      <origin xyz="0.16 -0.01 0.02" rpy="0 0.5 -0.2"/>
      <mass value="2.2"/>
      <inertia ixx="0.004" ixy="0.0004" ixz="-0.0006" iyy="0.031" iyz="0.0002" izz="0.03"/>
    </inertial>
  </link>
  <link name="l5">
    <inertial>
      <origin xyz="0.01 0.02 0.07" rpy="-0.6 -0.1 0.9"/>
      <mass value="1.4"/>
      <inertia ixx="0.0052" ixy="-0.0003" ixz="0.0004" iyy="0.0049" iyz="0.0006" izz="0.0021"/>
    </inertial>
  </link>
  <link name="l6_frame"/>
  <link name="l6">
    <inertial>
      <origin xyz="-0.01 0.03 0.02" rpy="0.2 0.4 -0.7"/>
      <mass value="1.1"/>
      <inertia ixx="0.0019" ixy="0.0001" ixz="0.0002" iyy="0.0023" iyz="-0.0002" izz="0.0016"/>
    </inertial>
  </link>
  <link name="l7">
    <inertial>
      <origin xyz="0.005 -0.004 0.025" rpy="1.1 -0.3 0.2"/>
      <mass value="0.6"/>
      <inertia ixx="0.0007" ixy="0.00005" ixz="-0.00004" iyy="0.0006" iyz="0.00003" izz="0.0009"/>
    </inertial>
  </link>
  <link name="flange"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.03 -0.01 0.18" rpy="0.05 -0.03 0.4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="180" velocity="2"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.02 0.04 0.21" rpy="1.2 0.1 -0.2"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-2.0" upper="2.0" effort="180" velocity="2"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.41 -0.02 0.03" rpy="-0.3 0.2 0.15"/>
    <axis xyz="0 -1 0"/>
    <limit effort="120" velocity="2"/>
  </joint>
  <joint name="l3_mount_joint" type="fixed">
    <parent link="l3"/><child link="l3_mount"/>
    <origin xyz="0.01 0.18 -0.02" rpy="0.9 -0.4 0.6"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="l3_mount"/><child link="l4"/>
    <origin xyz="0.05 0.02 0.07" rpy="0.2 -1.1 0.3"/>
    <axis xyz="0.6666666666666666 0.3333333333333333 0.6666666666666666"/>
    <limit lower="-2.6" upper="2.6" effort="90" velocity="2.5"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0.33 0.01 -0.015" rpy="-0.5 0.3 1.0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="3"/>
  </joint>
  <joint name="j6_offset" type="fixed">
    <parent link="l5"/><child link="l6_frame"/>
    <origin xyz="0.0 0.03 0.12" rpy="0.0 0.7 0.0"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="l6_frame"/><child link="l6"/>
    <origin xyz="0.01 0.0 0.02" rpy="0.4 0.0 -0.6"/>
    <axis xyz="0 0.8 -0.6"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="3"/>
  </joint>
  <joint name="j7" type="revolute">
    <parent link="l6"/><child link="l7"/>
    <origin xyz="0.02 0.06 0.05" rpy="-0.8 0.2 0.1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="20" velocity="3"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="l7"/><child link="flange"/>
    <origin xyz="0.0 0.01 0.07" rpy="0.3 -0.2 0.5"/>
  </joint>
</robot>
