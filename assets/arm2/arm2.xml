<!-- Two-link planar arm of Miossec, Yokoi, Kheddar, section III, with the numbers of its README.
     Vertical x-z plane, gravity -z. Both hinges turn about -y so that a positive angle moves
     +x towards +z. theta1 is absolute (link 1 against x), theta2 relative (link 2 against link 1). -->
<mujoco model="arm2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <custom>
    <!-- Motor constants per actuator, in actuator order, read by mjtraj.model. -->
    <numeric name="motor_resistance" data="1.0 1.0"/>    <!-- R, ohm (28) -->
    <numeric name="motor_kem" data="5.0 5.0"/>           <!-- K_em, N.m/A (28) -->
    <numeric name="motor_torque_max" data="20.0 20.0"/>  <!-- u_max at zero speed, N.m (25) -->
    <numeric name="motor_speed_max" data="6.0 6.0"/>     <!-- joint speed at zero torque, rad/s (25) -->
  </custom>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="theta1" type="hinge" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
      <!-- uniform rod, l = 0.25 m, m = 2.0 kg: I = m l^2 / 12 = 0.0104166... about y and z -->
      <inertial pos="0.125 0 0" mass="2.0" diaginertia="1e-6 0.010416666666666666 0.010416666666666666"/>
      <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.015" contype="0" conaffinity="0" mass="0"/>
      <body name="link2" pos="0.25 0 0">
        <joint name="theta2" type="hinge" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
        <!-- uniform rod, l = 0.25 m, m = 1.5 kg: I = 0.0078125 -->
        <inertial pos="0.125 0 0" mass="1.5" diaginertia="1e-6 0.0078125 0.0078125"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.012" contype="0" conaffinity="0" mass="0"/>
        <site name="tip" pos="0.25 0 0" size="0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="u1" joint="theta1" ctrlrange="-20 20"/>
    <motor name="u2" joint="theta2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
