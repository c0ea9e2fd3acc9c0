<!-- An MJCF vehicle that uses the MJCF uamtool accepts, for the test that compares the chain read through
     Pinocchio with MuJoCo's compile of the same file (tests/model/test_mjcf.py): degrees with eulerseq zyx,
     default classes (top level, nested, childclass, class), hinge anchors off the body origin, a hinge axis
     that is not a unit vector, quat, unit axisangle, xyaxes and zaxis placements, diaginertia and fullinertia
     with rotated inertials, damping and armature (not read), locked rotors on the base and a locked finger on
     the last link, bodies without joints (with mass, and massless without geoms), the tip a site of the last
     link or the fixed tool body, the camera a site of the base, geoms and lights that carry no mass. -->
<mujoco model="features">
  <compiler angle="degree" eulerseq="zyx" autolimits="true"/>
  <default>
    <joint axis="0 1 0" range="-90 90" damping="0.1" armature="0.01"/>
    <site size="0.01"/>
    <default class="wrist">
      <joint axis="1 0 0"/>
      <default class="wrist_narrow">
        <joint range="-45 60"/>
      </default>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 3"/>
    <geom type="plane" size="2 2 0.1"/>
    <body name="base" pos="0.3 -0.2 1.0" euler="20 -10 5">
      <freejoint name="floating_base"/>
      <inertial pos="0.01 -0.02 0.005" quat="0.9 0.1 0.2 0.3" mass="3.2" diaginertia="0.07 0.08 0.12"/>
      <geom type="box" size="0.2 0.2 0.05"/>
      <site name="cam" pos="0.26 0 -0.02" xyaxes="0 -1 0 0.2 0 -1"/>
      <body name="rotor1" pos="0.2 0.2 0.05">
        <joint name="rotor1_spin" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.02" diaginertia="1e-5 1e-5 2e-5"/>
      </body>
      <body name="rotor2" pos="-0.2 -0.2 0.05" euler="0 0 30">
        <joint name="rotor2_spin" axis="0 0 1"/>
        <inertial pos="0 0 0.01" mass="0.02" diaginertia="1e-5 1e-5 2e-5"/>
      </body>
      <body name="camera_mount" pos="0.25 0 -0.02" zaxis="1 0 0.2">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
      </body>
      <body name="link1" pos="0 0 -0.1" axisangle="1 0 0 180">
        <joint name="j1" axis="0 0 1" range="-170 170" pos="0 0 0.02"/>
        <inertial pos="0.01 0 0.03" mass="0.2" fullinertia="3e-4 2e-4 2.5e-4 1e-5 -2e-5 3e-5"/>
        <body name="link2" pos="0.03 0 0.05" xyaxes="1 0 0 0 0 1">
          <joint name="j2"/>
          <inertial pos="0.1 0 0" euler="10 20 30" mass="0.25" diaginertia="1e-4 3e-4 3e-4"/>
          <body name="spacer" pos="0.2 0 0" quat="0.9 0 0.3 0.1">
            <inertial pos="0.01 0.01 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
            <body name="marker" pos="0 0.02 0">
              <site name="marker_site"/>
            </body>
            <body name="link3" pos="0.02 0 0" childclass="wrist">
              <joint name="j3" pos="0.01 0 0"/>
              <inertial pos="0 0.05 0" mass="0.2" diaginertia="7e-5 7e-5 7e-5"/>
              <geom type="capsule" size="0.02 0.05" contype="0" conaffinity="0" mass="0"/>
              <body name="link4" pos="0 0.1 0" euler="30 0 -15">
                <joint name="j4" class="wrist_narrow" axis="0 2 1"/>
                <inertial pos="0 0 0.03" mass="0.15" diaginertia="5e-5 5e-5 3e-5"/>
                <site name="tip" pos="0.01 0 0.1" euler="10 20 0"/>
                <body name="finger" pos="0.02 0 0.06">
                  <joint name="finger_slide" type="slide" axis="1 0 0" range="0 0.02"/>
                  <inertial pos="0 0 0.01" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
                </body>
                <body name="tool" pos="0 0 0.08" euler="0 90 0">
                  <inertial pos="0 0 0.01" mass="0.03" diaginertia="2e-6 2e-6 2e-6"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
