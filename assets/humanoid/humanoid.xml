<!-- HRP-2-like humanoid for mjtraj: free-floating pelvis with the torso, head and arms lumped in
     it, two 6-DoF legs (hip yaw, roll, pitch; knee; ankle pitch, roll), rectangular feet with a
     contact site at each sole corner. x forward, y left, z up. The three hip axes meet at the hip
     point and the two ankle axes at the ankle point, so each leg has a closed-form inverse model.
     One joint per body (pinocchio's composite joints have wrong derivatives in pinocchio 4.1). Every
     number: README.md beside this file. -->
<mujoco model="humanoid">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <custom>
    <!-- per actuator, in actuator order: left leg hip_yaw hip_roll hip_pitch knee ankle_pitch ankle_roll, then right -->
    <numeric name="motor_resistance" data="0.4 0.3 0.2 0.2 0.3 0.4 0.4 0.3 0.2 0.2 0.3 0.4"/>
    <numeric name="motor_kem" data="1.5 2.5 3.0 3.0 2.5 2.0 1.5 2.5 3.0 3.0 2.5 2.0"/>
    <numeric name="motor_torque_max" data="80 150 200 250 150 100 80 150 200 250 150 100"/>
    <numeric name="motor_speed_max" data="6 6 7 8 7 6 6 6 7 8 7 6"/>
    <numeric name="friction" data="0.8"/>
  </custom>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.72 0.78 1" friction="0.8 0.005 0.0001"/>
    <joint damping="0" armature="0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" contype="1" conaffinity="1" rgba="0.85 0.85 0.85 1"/>
    <body name="pelvis" pos="0 0 0.653201">
      <freejoint name="root"/>
      <!-- pelvis, torso, head and arms: 38 kg, CoM 0.2 m above the hip line -->
      <inertial pos="0 0 0.2" mass="38" diaginertia="1.4 1.27 0.41"/>
      <geom type="box" pos="0 0 0.25" size="0.1 0.15 0.3" mass="0"/>
      <site name="pelvis" pos="0 0 0" size="0.02"/>
      <body name="hip_yaw_l" pos="0 0.07 0">
        <joint name="hip_yaw_l" type="hinge" axis="0 0 1" range="-0.6 0.6"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.002 0.002 0.002"/>
        <body name="hip_roll_l">
          <joint name="hip_roll_l" type="hinge" axis="1 0 0" range="-0.5 0.5"/>
          <inertial pos="0 0 0" mass="0.8" diaginertia="0.002 0.002 0.002"/>
          <body name="thigh_l">
            <joint name="hip_pitch_l" type="hinge" axis="0 1 0" range="-1.8 0.6"/>
            <inertial pos="0 0 -0.15" mass="5" diaginertia="0.04 0.04 0.008"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" mass="0"/>
            <body name="shank_l" pos="0 0 -0.3">
              <joint name="knee_l" type="hinge" axis="0 1 0" range="0 2.4"/>
              <inertial pos="0 0 -0.15" mass="3" diaginertia="0.025 0.025 0.004"/>
              <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04" mass="0"/>
              <body name="ankle_l" pos="0 0 -0.3">
                <joint name="ankle_pitch_l" type="hinge" axis="0 1 0" range="-0.9 0.9"/>
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.001 0.001 0.001"/>
                <body name="foot_l">
                  <joint name="ankle_roll_l" type="hinge" axis="1 0 0" range="-0.5 0.5"/>
                  <inertial pos="0.03 0 -0.05" mass="1.2" diaginertia="0.0015 0.005 0.006"/>
                  <geom name="sole_l" type="box" pos="0.03 0 -0.07" size="0.11 0.06 0.01" mass="0" contype="1" conaffinity="1"/>
                  <site name="ankle_l" pos="0 0 0" size="0.01"/>
                  <site name="sole_l" pos="0.03 0 -0.08" size="0.01"/>
                  <site name="front_left_l" pos="0.14 0.06 -0.08" size="0.008"/>
                  <site name="front_right_l" pos="0.14 -0.06 -0.08" size="0.008"/>
                  <site name="back_left_l" pos="-0.08 0.06 -0.08" size="0.008"/>
                  <site name="back_right_l" pos="-0.08 -0.06 -0.08" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="hip_yaw_r" pos="0 -0.07 0">
        <joint name="hip_yaw_r" type="hinge" axis="0 0 1" range="-0.6 0.6"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.002 0.002 0.002"/>
        <body name="hip_roll_r">
          <joint name="hip_roll_r" type="hinge" axis="1 0 0" range="-0.5 0.5"/>
          <inertial pos="0 0 0" mass="0.8" diaginertia="0.002 0.002 0.002"/>
          <body name="thigh_r">
            <joint name="hip_pitch_r" type="hinge" axis="0 1 0" range="-1.8 0.6"/>
            <inertial pos="0 0 -0.15" mass="5" diaginertia="0.04 0.04 0.008"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" mass="0"/>
            <body name="shank_r" pos="0 0 -0.3">
              <joint name="knee_r" type="hinge" axis="0 1 0" range="0 2.4"/>
              <inertial pos="0 0 -0.15" mass="3" diaginertia="0.025 0.025 0.004"/>
              <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04" mass="0"/>
              <body name="ankle_r" pos="0 0 -0.3">
                <joint name="ankle_pitch_r" type="hinge" axis="0 1 0" range="-0.9 0.9"/>
                <inertial pos="0 0 0" mass="0.4" diaginertia="0.001 0.001 0.001"/>
                <body name="foot_r">
                  <joint name="ankle_roll_r" type="hinge" axis="1 0 0" range="-0.5 0.5"/>
                  <inertial pos="0.03 0 -0.05" mass="1.2" diaginertia="0.0015 0.005 0.006"/>
                  <geom name="sole_r" type="box" pos="0.03 0 -0.07" size="0.11 0.06 0.01" mass="0" contype="1" conaffinity="1"/>
                  <site name="ankle_r" pos="0 0 0" size="0.01"/>
                  <site name="sole_r" pos="0.03 0 -0.08" size="0.01"/>
                  <site name="front_left_r" pos="0.14 0.06 -0.08" size="0.008"/>
                  <site name="front_right_r" pos="0.14 -0.06 -0.08" size="0.008"/>
                  <site name="back_left_r" pos="-0.08 0.06 -0.08" size="0.008"/>
                  <site name="back_right_r" pos="-0.08 -0.06 -0.08" size="0.008"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <!-- standing, knees bent 0.6 rad, ankles under the hips, soles flat on the floor -->
    <key name="stand" qpos="0 0 0.653201 1 0 0 0 0 0 -0.3 0.6 -0.3 0 0 0 -0.3 0.6 -0.3 0"/>
  </keyframe>
  <actuator>
    <motor name="hip_yaw_l" joint="hip_yaw_l" ctrlrange="-80 80"/>
    <motor name="hip_roll_l" joint="hip_roll_l" ctrlrange="-150 150"/>
    <motor name="hip_pitch_l" joint="hip_pitch_l" ctrlrange="-200 200"/>
    <motor name="knee_l" joint="knee_l" ctrlrange="-250 250"/>
    <motor name="ankle_pitch_l" joint="ankle_pitch_l" ctrlrange="-150 150"/>
    <motor name="ankle_roll_l" joint="ankle_roll_l" ctrlrange="-100 100"/>
    <motor name="hip_yaw_r" joint="hip_yaw_r" ctrlrange="-80 80"/>
    <motor name="hip_roll_r" joint="hip_roll_r" ctrlrange="-150 150"/>
    <motor name="hip_pitch_r" joint="hip_pitch_r" ctrlrange="-200 200"/>
    <motor name="knee_r" joint="knee_r" ctrlrange="-250 250"/>
    <motor name="ankle_pitch_r" joint="ankle_pitch_r" ctrlrange="-150 150"/>
    <motor name="ankle_roll_r" joint="ankle_roll_r" ctrlrange="-100 100"/>
  </actuator>
</mujoco>
