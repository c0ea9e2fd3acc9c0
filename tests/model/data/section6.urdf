<?xml version="1.0"?>
<!-- The Section VI quadrotor with its 6-DoF arm, written by hand from Table I (modified DH) of
     uamtool/model/vehicles/section6_quadrotor.toml: each joint origin is RotX(alpha) TransX(a)
     RotZ(theta_offset) TransZ(d) of its DH row, the first one after the mount (10 cm below B,
     RotX(180 deg)). Link inertias: solid spheres of radius 3 cm (0.4 m r^2). -->
<robot name="section6-quadrotor-urdf">
  <link name="base_link">
    <inertial><mass value="3.81"/><inertia ixx="0.075" iyy="0.075" izz="0.13" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <!-- four rotors, free-spinning: locked by the reader; their 10 g each go to the base (3.85 kg) -->
  <joint name="rotor1_spin" type="continuous"><parent link="base_link"/><child link="rotor1"/>
    <origin xyz="0.21213203435596426 0.21213203435596426 0.05"/><axis xyz="0 0 1"/></joint>
  <link name="rotor1"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rotor2_spin" type="continuous"><parent link="base_link"/><child link="rotor2"/>
    <origin xyz="-0.21213203435596426 0.21213203435596426 0.05"/><axis xyz="0 0 1"/></joint>
  <link name="rotor2"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rotor3_spin" type="continuous"><parent link="base_link"/><child link="rotor3"/>
    <origin xyz="-0.21213203435596426 -0.21213203435596426 0.05"/><axis xyz="0 0 1"/></joint>
  <link name="rotor3"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rotor4_spin" type="continuous"><parent link="base_link"/><child link="rotor4"/>
    <origin xyz="0.21213203435596426 -0.21213203435596426 0.05"/><axis xyz="0 0 1"/></joint>
  <link name="rotor4"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>

  <!-- the camera's optical frame: 50 cm ahead, rpy (150, 0, -90) deg -->
  <joint name="camera_joint" type="fixed"><parent link="base_link"/><child link="camera_optical_frame"/>
    <origin xyz="0.5 0 0" rpy="2.6179938779914944 0 -1.5707963267948966"/></joint>
  <link name="camera_optical_frame"/>

  <!-- row 1: theta 0, d 0, a 0, alpha 0, after the mount -->
  <joint name="shoulder_yaw" type="revolute"><parent link="base_link"/><child link="upper_yaw"/>
    <origin xyz="0 0 -0.1" rpy="3.141592653589793 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" velocity="2.0" effort="10"/></joint>
  <link name="upper_yaw">
    <inertial><origin xyz="-0.015 0 0"/><mass value="0.15"/><inertia ixx="5.4e-05" iyy="5.4e-05" izz="5.4e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="-0.015 0 0"/><geometry><mesh filename="package://data/meshes/box.stl" scale="0.04 0.04 0.04"/></geometry></visual>
  </link>
  <!-- row 2: theta 0, d 0, a -L2 = -0.03, alpha 90 -->
  <joint name="shoulder_pitch" type="revolute"><parent link="upper_yaw"/><child link="upper_arm"/>
    <origin xyz="-0.03 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="3.141592653589793" velocity="2.0" effort="10"/></joint>
  <link name="upper_arm">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.25"/><inertia ixx="9e-05" iyy="9e-05" izz="9e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.1 0 0"/><geometry><mesh filename="meshes/box.stl" scale="0.2 0.03 0.03"/></geometry></visual>
  </link>
  <!-- row 3: theta 90, d 0, a L3 = 0.20, alpha 0 -->
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.2 0 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="0.5235987755982988" velocity="2.0" effort="10"/></joint>
  <link name="forearm">
    <inertial><origin xyz="0 -0.1 0"/><mass value="0.2"/><inertia ixx="7.2e-05" iyy="7.2e-05" izz="7.2e-05" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <!-- row 4: theta 0, d L4 = 0.20, a 0, alpha 90: RotX(90) TransZ(0.2) = (0, -0.2, 0) -->
  <joint name="wrist_roll" type="revolute"><parent link="forearm"/><child link="wrist1"/>
    <origin xyz="0 -0.2 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="2.6179938779914944" velocity="2.0" effort="10"/></joint>
  <link name="wrist1">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.2"/><inertia ixx="7.2e-05" iyy="7.2e-05" izz="7.2e-05" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <!-- row 5: theta 0, d 0, a 0, alpha -90 -->
  <joint name="wrist_pitch" type="revolute"><parent link="wrist1"/><child link="wrist2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="1.9198621771937625" velocity="2.0" effort="10"/></joint>
  <link name="wrist2">
    <inertial><origin xyz="0 -0.05 0"/><mass value="0.1"/><inertia ixx="3.6e-05" iyy="3.6e-05" izz="3.6e-05" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <!-- row 6: theta 0, d L6 = 0.10, a 0, alpha 90: (0, -0.1, 0) -->
  <joint name="gripper_roll" type="revolute"><parent link="wrist2"/><child link="hand"/>
    <origin xyz="0 -0.1 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.0" effort="10"/></joint>
  <link name="hand">
    <inertial><origin xyz="0 0 0.04"/><mass value="0.25"/><inertia ixx="9e-05" iyy="9e-05" izz="9e-05" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <!-- the end effector E is frame {6} -->
  <joint name="gripper_joint" type="fixed"><parent link="hand"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="gripper"/>
</robot>
