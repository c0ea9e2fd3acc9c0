<?xml version="1.0"?>
<!-- A 7-DoF arm (yaw, pitch, roll, elbow, roll, pitch, roll), 1.2 kg, 0.51 m reach, hanging down at q = 0; joint 2's frame is turned, joint 5 turns about -z, joint 7 has no velocity limit (0). Root link 'mount' is placed by [arm] mount_* of uam7.toml. Generated once, kept as data. -->
<robot name="uam7-arm">
  <link name="mount"/>
  <joint name="j1_yaw" type="revolute"><parent link="mount"/><child link="l1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/><axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.617993877991494" upper="2.617993877991494" velocity="2.5" effort="5"/></joint>
  <link name="l1">
    <inertial><origin xyz="0.0 0.0 -0.02" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="4.66667e-05" iyy="4.66667e-05" izz="4e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.02"/><geometry><cylinder radius="0.02" length="0.04"/></geometry></visual>
  </link>
  <joint name="j2_shoulder_pitch" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.0 0.0 -0.04" rpy="-1.570796326794897 0.0 0.0"/><axis xyz="0.0 0.0 1.0"/>
    <limit lower="-1.74532925199433" upper="1.74532925199433" velocity="2.5" effort="5"/></joint>
  <link name="l2">
    <inertial><origin xyz="0.0 0.015 0.0" rpy="0 0 0"/><mass value="0.15"/><inertia ixx="2.625e-05" iyy="2.625e-05" izz="3e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.015 0.0"/><geometry><cylinder radius="0.02" length="0.03"/></geometry></visual>
  </link>
  <joint name="j3_upper_roll" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.0 0.03 0.0" rpy="1.570796326794897 0.0 0.0"/><axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.617993877991494" upper="2.617993877991494" velocity="2.5" effort="5"/></joint>
  <link name="l3">
    <inertial><origin xyz="0.0 0.0 -0.075" rpy="0 0 0"/><mass value="0.25"/><inertia ixx="0.00049375" iyy="0.00049375" izz="5e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.075"/><geometry><cylinder radius="0.02" length="0.15"/></geometry></visual>
  </link>
  <joint name="j4_elbow" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.0 0.0 -0.15" rpy="0.0 0.0 0.0"/><axis xyz="0.0 1.0 0.0"/>
    <limit lower="-0.174532925199433" upper="2.617993877991494" velocity="2.5" effort="5"/></joint>
  <link name="l4">
    <inertial><origin xyz="0.0 0.0 -0.015" rpy="0 0 0"/><mass value="0.15"/><inertia ixx="2.625e-05" iyy="2.625e-05" izz="3e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.015"/><geometry><cylinder radius="0.02" length="0.03"/></geometry></visual>
  </link>
  <joint name="j5_forearm_roll" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.0 0.0 -0.03" rpy="0.0 0.0 0.0"/><axis xyz="0.0 0.0 -1.0"/>
    <limit lower="-2.617993877991494" upper="2.617993877991494" velocity="2.5" effort="5"/></joint>
  <link name="l5">
    <inertial><origin xyz="0.0 0.0 -0.07" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="0.000346667" iyy="0.000346667" izz="4e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.07"/><geometry><cylinder radius="0.02" length="0.14"/></geometry></visual>
  </link>
  <joint name="j6_wrist_pitch" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0.0 0.0 -0.14" rpy="0.0 0.0 0.0"/><axis xyz="0.0 1.0 0.0"/>
    <limit lower="-2.094395102393195" upper="2.094395102393195" velocity="2.5" effort="5"/></joint>
  <link name="l6">
    <inertial><origin xyz="0.0 0.0 -0.025" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="3.08333e-05" iyy="3.08333e-05" izz="2e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.025"/><geometry><cylinder radius="0.02" length="0.05"/></geometry></visual>
  </link>
  <joint name="j7_wrist_roll" type="revolute"><parent link="l6"/><child link="l7"/>
    <origin xyz="0.0 0.0 -0.05" rpy="0.0 0.0 0.0"/><axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.96705972839036" upper="2.96705972839036" velocity="0" effort="5"/></joint>
  <link name="l7">
    <inertial><origin xyz="0.0 0.0 -0.035" rpy="0 0 0"/><mass value="0.15"/><inertia ixx="7.625e-05" iyy="7.625e-05" izz="3e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.035"/><geometry><cylinder radius="0.02" length="0.07"/></geometry></visual>
  </link>
  <!-- the gripper: E, 0.07 m below the last joint, z pointing along the arm (down at q = 0) -->
  <joint name="gripper_joint" type="fixed"><parent link="l7"/><child link="gripper"/><origin xyz="0 0 -0.07" rpy="3.141592653589793 0 0"/></joint>
  <link name="gripper"/>
</robot>
