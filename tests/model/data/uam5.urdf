<?xml version="1.0"?>
<!-- A 5-DoF arm (shoulder roll about x, three pitches about y, wrist yaw about the gripper axis: with the base's x, y, z and yaw they span every gripper twist with the gripper pointing down), 1.1 kg, 0.51 m reach, hanging down at q = 0; root link 'mount' is placed by [arm] mount_* of uam5.toml. Generated once, kept as data. -->
<robot name="uam5-arm">
  <link name="mount"/>
  <joint name="shoulder_roll" type="revolute"><parent link="mount"/><child link="turret"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/><axis xyz="1.0 0.0 0.0"/>
    <limit lower="-1.570796326794897" upper="1.570796326794897" velocity="3.0" effort="5"/></joint>
  <link name="turret">
    <inertial><origin xyz="0.0 0.0 -0.02" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="4.66667e-05" iyy="4.66667e-05" izz="4e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.02"/><geometry><cylinder radius="0.02" length="0.04"/></geometry></visual>
  </link>
  <joint name="shoulder" type="revolute"><parent link="turret"/><child link="upper_arm"/>
    <origin xyz="0.0 0.0 -0.04" rpy="0.0 0.0 0.0"/><axis xyz="0.0 1.0 0.0"/>
    <limit lower="-1.74532925199433" upper="1.74532925199433" velocity="3.0" effort="5"/></joint>
  <link name="upper_arm">
    <inertial><origin xyz="0.0 0.0 -0.09" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="0.00084" iyy="0.00084" izz="6e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.09"/><geometry><cylinder radius="0.02" length="0.18"/></geometry></visual>
  </link>
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.0 0.0 -0.18" rpy="0.0 0.0 0.0"/><axis xyz="0.0 1.0 0.0"/>
    <limit lower="-0.174532925199433" upper="2.617993877991494" velocity="3.0" effort="5"/></joint>
  <link name="forearm">
    <inertial><origin xyz="0.0 0.0 -0.085" rpy="0 0 0"/><mass value="0.25"/><inertia ixx="0.000627083" iyy="0.000627083" izz="5e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.085"/><geometry><cylinder radius="0.02" length="0.17"/></geometry></visual>
  </link>
  <joint name="wrist_pitch" type="revolute"><parent link="forearm"/><child link="wrist"/>
    <origin xyz="0.0 0.0 -0.17" rpy="0.0 0.0 0.0"/><axis xyz="0.0 1.0 0.0"/>
    <limit lower="-2.094395102393195" upper="2.094395102393195" velocity="3.0" effort="5"/></joint>
  <link name="wrist">
    <inertial><origin xyz="0.0 0.0 -0.025" rpy="0 0 0"/><mass value="0.15"/><inertia ixx="4.625e-05" iyy="4.625e-05" izz="3e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.025"/><geometry><cylinder radius="0.02" length="0.05"/></geometry></visual>
  </link>
  <joint name="wrist_yaw" type="revolute"><parent link="wrist"/><child link="hand"/>
    <origin xyz="0.0 0.0 -0.05" rpy="0.0 0.0 0.0"/><axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.96705972839036" upper="2.96705972839036" velocity="3.0" effort="5"/></joint>
  <link name="hand">
    <inertial><origin xyz="0.0 0.0 -0.035" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="0.000101667" iyy="0.000101667" izz="4e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.035"/><geometry><cylinder radius="0.02" length="0.07"/></geometry></visual>
  </link>
  <!-- the gripper: E, 0.07 m below the last joint, z pointing along the arm (down at q = 0) -->
  <joint name="gripper_joint" type="fixed"><parent link="hand"/><child link="gripper"/><origin xyz="0 0 -0.07" rpy="3.141592653589793 0 0"/></joint>
  <link name="gripper"/>
</robot>
