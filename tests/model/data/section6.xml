<!-- The Section VI quadrotor's base and 6-DoF arm as MJCF, written by hand from Table I (modified DH) of
     uamtool/model/vehicles/section6_quadrotor.toml: each body is RotX(alpha) TransX(a) RotZ(theta_offset)
     TransZ(d) of its DH row (euler = "alpha 0 theta", intrinsic x-y-z), its hinge about z at the body
     origin. Link inertias: solid spheres of radius 3 cm (0.4 m r^2). -->
<mujoco model="section6-quadrotor-mjcf">
  <compiler angle="radian" eulerseq="xyz" autolimits="true"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="floating_base"/>
      <inertial pos="0 0 0" mass="3.85" diaginertia="0.075 0.075 0.13"/>
      <geom type="box" size="0.2 0.2 0.05" contype="0" conaffinity="0"/>
      <!-- the camera's optical frame: 50 cm ahead, rpy (150, 0, -90) deg = RotZ(-90) RotX(150): its x axis
           is -y of B, its y axis RotZ(-90) (0, cos 150, sin 150) = (-cos 30, 0, 1/2) -->
      <site name="camera_optical" pos="0.5 0 0" xyaxes="0 -1 0 -0.8660254037844386 0 0.5"/>
      <!-- row 1 after the mount (10 cm below B, RotX(180)) -->
      <body name="link1" pos="0 0 -0.1" euler="3.141592653589793 0 0">
        <joint name="joint1" axis="0 0 1" range="-1.5707963267948966 1.5707963267948966"/>
        <inertial pos="-0.015 0 0" mass="0.15" diaginertia="5.4e-05 5.4e-05 5.4e-05"/>
        <!-- row 2: a = -0.03, alpha = 90 -->
        <body name="link2" pos="-0.03 0 0" euler="1.5707963267948966 0 0">
          <joint name="joint2" axis="0 0 1" range="0 3.141592653589793"/>
          <inertial pos="0.1 0 0" mass="0.25" diaginertia="9e-05 9e-05 9e-05"/>
          <!-- row 3: theta = 90, a = 0.2 -->
          <body name="link3" pos="0.2 0 0" euler="0 0 1.5707963267948966">
            <joint name="joint3" axis="0 0 1" range="-2.6179938779914944 0.5235987755982988"/>
            <inertial pos="0 -0.1 0" mass="0.2" diaginertia="7.2e-05 7.2e-05 7.2e-05"/>
            <!-- row 4: d = 0.2, alpha = 90: RotX(90) TransZ(0.2) = (0, -0.2, 0) -->
            <body name="link4" pos="0 -0.2 0" euler="1.5707963267948966 0 0">
              <joint name="joint4" axis="0 0 1" range="-2.6179938779914944 2.6179938779914944"/>
              <inertial pos="0 0 0.01" mass="0.2" diaginertia="7.2e-05 7.2e-05 7.2e-05"/>
              <!-- row 5: alpha = -90 -->
              <body name="link5" euler="-1.5707963267948966 0 0">
                <joint name="joint5" axis="0 0 1" range="-1.9198621771937625 1.9198621771937625"/>
                <inertial pos="0 -0.05 0" mass="0.1" diaginertia="3.6e-05 3.6e-05 3.6e-05"/>
                <!-- row 6: d = 0.1, alpha = 90: (0, -0.1, 0) -->
                <body name="link6" pos="0 -0.1 0" euler="1.5707963267948966 0 0">
                  <joint name="joint6" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604"/>
                  <inertial pos="0 0 0.04" mass="0.25" diaginertia="9e-05 9e-05 9e-05"/>
                  <site name="gripper"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
