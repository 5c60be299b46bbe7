<!-- Planar biped for mjtraj: torso with pelvis, two thighs, two shanks, two flat feet.
     Sagittal x-z plane, gravity -z. Root: slide x, slide z, pitch (hinge about -y). Every hinge
     turns about -y, so a positive angle turns +x towards +z (counter-clockwise seen from +y... from
     -y looking at the x-z plane with x right and z up). Numbers: README.md beside this file. -->
<mujoco model="planar_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <custom>
    <!-- Motor constants per actuator, in actuator order (hip_l knee_l ankle_l hip_r knee_r ankle_r). -->
    <numeric name="motor_resistance" data="0.3 0.3 0.3 0.3 0.3 0.3"/>      <!-- R, ohm -->
    <numeric name="motor_kem" data="2.0 2.0 1.5 2.0 2.0 1.5"/>             <!-- K_em, N.m/A (at the joint) -->
    <numeric name="motor_torque_max" data="150 150 100 150 150 100"/>     <!-- u_max, N.m -->
    <numeric name="motor_speed_max" data="8 8 8 8 8 8"/>                  <!-- rad/s at zero torque -->
    <numeric name="friction" data="0.8"/>                                 <!-- Coulomb mu of sole on floor -->
  </custom>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <joint damping="0" armature="0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="5 1 0.1" contype="1" conaffinity="1" friction="0.8 0.005 0.0001" rgba="0.85 0.85 0.85 1"/>
    <!-- at the origin, so that the root coordinates (x, z, pitch) are the hip axis's pose -->
    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 -1 0"/>
      <!-- torso with pelvis, head and arms lumped: 30 kg, CoM 0.25 m above the hip axis -->
      <inertial pos="0 0 0.25" mass="30" diaginertia="1.2 1.2 0.3"/>
      <geom type="box" pos="0 0 0.25" size="0.1 0.15 0.25" mass="0"/>
      <site name="pelvis" pos="0 0 0" size="0.02"/>
      <body name="thigh_l" pos="0 0.1 0">
        <joint name="hip_l" type="hinge" axis="0 -1 0" range="-1.2 2.0"/>
        <inertial pos="0 0 -0.15" mass="7" diaginertia="0.055 0.055 0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" mass="0"/>
        <body name="shank_l" pos="0 0 -0.3">
          <joint name="knee_l" type="hinge" axis="0 -1 0" range="-2.4 0.0"/>
          <inertial pos="0 0 -0.15" mass="3.5" diaginertia="0.027 0.027 0.004"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04" mass="0"/>
          <body name="foot_l" pos="0 0 -0.3">
            <joint name="ankle_l" type="hinge" axis="0 -1 0" range="-0.8 0.8"/>
            <inertial pos="0.05 0 -0.04" mass="1" diaginertia="0.001 0.0035 0.004"/>
            <geom name="sole_l" type="box" pos="0.05 0 -0.04" size="0.1 0.05 0.02" mass="0" contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
            <site name="heel_l" pos="-0.05 0 -0.06" size="0.01"/>
            <site name="toe_l" pos="0.15 0 -0.06" size="0.01"/>
            <site name="sole_l" pos="0 0 -0.06" size="0.01"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.1 0">
        <joint name="hip_r" type="hinge" axis="0 -1 0" range="-1.2 2.0"/>
        <inertial pos="0 0 -0.15" mass="7" diaginertia="0.055 0.055 0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" mass="0"/>
        <body name="shank_r" pos="0 0 -0.3">
          <joint name="knee_r" type="hinge" axis="0 -1 0" range="-2.4 0.0"/>
          <inertial pos="0 0 -0.15" mass="3.5" diaginertia="0.027 0.027 0.004"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.04" mass="0"/>
          <body name="foot_r" pos="0 0 -0.3">
            <joint name="ankle_r" type="hinge" axis="0 -1 0" range="-0.8 0.8"/>
            <inertial pos="0.05 0 -0.04" mass="1" diaginertia="0.001 0.0035 0.004"/>
            <geom name="sole_r" type="box" pos="0.05 0 -0.04" size="0.1 0.05 0.02" mass="0" contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
            <site name="heel_r" pos="-0.05 0 -0.06" size="0.01"/>
            <site name="toe_r" pos="0.15 0 -0.06" size="0.01"/>
            <site name="sole_r" pos="0 0 -0.06" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <!-- standing in double support, hips 0.62 m high, ankles 0.05 m behind and ahead -->
    <key name="stand" qpos="0.000000 0.620000 0.000000 0.267673 -0.713446 0.445773 0.445773 -0.713446 0.267673"/>
  </keyframe>
  <actuator>
    <motor name="hip_l" joint="hip_l" ctrlrange="-150 150"/>
    <motor name="knee_l" joint="knee_l" ctrlrange="-150 150"/>
    <motor name="ankle_l" joint="ankle_l" ctrlrange="-100 100"/>
    <motor name="hip_r" joint="hip_r" ctrlrange="-150 150"/>
    <motor name="knee_r" joint="knee_r" ctrlrange="-150 150"/>
    <motor name="ankle_r" joint="ankle_r" ctrlrange="-100 100"/>
  </actuator>
</mujoco>
