<!--
  quadmpc cf2: a Crazyflie 2.x-class micro quadrotor (27 g) with the identified parameters of
  Foerster (2015, ETH Zurich): inertia, thrust and torque coefficients, one site-based motor per
  rotor. Every number is explained in README.md next to this file.

  Frames: body x forward, y left, z up; the origin is the centre of mass. Rotors in X
  configuration, numbered like the project's quadrotor (PX4 "Quadrotor X"): 1 front right CCW,
  2 rear left CCW, 3 front left CW, 4 rear right CW (seen from above).

  Requires MuJoCo 4.0.1 or later.
-->
<mujoco model="cf2">
  <compiler autolimits="true"/>

  <option timestep="0.001" integrator="RK4"/>

  <default>
    <default class="cf2">
      <geom mass="0" contype="0" conaffinity="0" group="2"/>
      <motor ctrlrange="0 0.1573"/>
      <site group="5" type="sphere" size="0.002"/>
      <default class="arm">
        <geom type="capsule" size="0.002" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="rotor">
        <geom type="cylinder" size="0.0225 0.0005"/>
        <default class="rotor_ccw">
          <geom rgba="0.2 0.4 0.9 0.45"/>
        </default>
        <default class="rotor_cw">
          <geom rgba="0.2 0.8 0.3 0.45"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="cf2" childclass="cf2">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.027" diaginertia="1.395e-5 1.436e-5 2.173e-5"/>
      <site name="imu" pos="0 0 0"/>
      <geom name="frame" type="box" size="0.015 0.015 0.004" rgba="0.25 0.25 0.28 1"/>
      <geom name="arm1" class="arm" fromto="0 0 0 0.0325 -0.0325 0" rgba="0.8 0.2 0.15 1"/>
      <geom name="arm2" class="arm" fromto="0 0 0 -0.0325 0.0325 0"/>
      <geom name="arm3" class="arm" fromto="0 0 0 0.0325 0.0325 0" rgba="0.8 0.2 0.15 1"/>
      <geom name="arm4" class="arm" fromto="0 0 0 -0.0325 -0.0325 0"/>
      <geom name="rotor1" class="rotor_ccw" pos="0.0325 -0.0325 0.005"/>
      <geom name="rotor2" class="rotor_ccw" pos="-0.0325 0.0325 0.005"/>
      <geom name="rotor3" class="rotor_cw" pos="0.0325 0.0325 0.005"/>
      <geom name="rotor4" class="rotor_cw" pos="-0.0325 -0.0325 0.005"/>
      <site name="thrust1" pos="0.0325 -0.0325 0.005"/>
      <site name="thrust2" pos="-0.0325 0.0325 0.005"/>
      <site name="thrust3" pos="0.0325 0.0325 0.005"/>
      <site name="thrust4" pos="-0.0325 -0.0325 0.005"/>
    </body>
  </worldbody>

  <actuator>
    <motor class="cf2" name="thrust1" site="thrust1" gear="0 0 1 0 0 -0.024424"/>
    <motor class="cf2" name="thrust2" site="thrust2" gear="0 0 1 0 0 -0.024424"/>
    <motor class="cf2" name="thrust3" site="thrust3" gear="0 0 1 0 0 0.024424"/>
    <motor class="cf2" name="thrust4" site="thrust4" gear="0 0 1 0 0 0.024424"/>
  </actuator>

  <!-- Linear rotor drag [N/(m/s)], body axes: the default quadrotor's per-kilogram values
       (0.447, 0.447, 0.871 1/s) times 0.027 kg; see README.md. -->
  <custom>
    <numeric name="rotor_drag" data="0.012069 0.012069 0.023517"/>
  </custom>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="0.0662175 0.0662175 0.0662175 0.0662175"/>
  </keyframe>
</mujoco>
