<!--
  quadmpc x2: a Skydio X2-class quadrotor written from the published parameters of MuJoCo
  Menagerie's skydio_x2/x2.xml (same bodies, masses, rotor sites, gears and ctrlrange), with
  primitive geoms instead of the mesh. Every number is explained in README.md next to this file.

  Frames: body x forward, y left, z up. The body origin is NOT the centre of mass: the rotors sit
  at two heights (0.05 m rear, 0.08 m front), so MuJoCo derives the inertia from the geoms and
  the contract reads the centre of mass and the inertia of the subtree from the compiled model.
  Rotor numbering as in Menagerie: 1 rear right, 2 rear left, 3 front left, 4 front right.
  Yaw gears: diagonal rotors share a spin (1 and 3: -0.0201, 2 and 4: +0.0201). Menagerie's file
  gives the two right-hand rotors the same sign, which makes the yaw torque a multiple of the
  roll torque (rank 3: mujoco_menagerie issue 219, fixed by pull request 220); see README.md.

  Requires MuJoCo 4.0.1 or later.
-->
<mujoco model="x2">
  <compiler autolimits="true"/>

  <option timestep="0.001" integrator="RK4"/>

  <default>
    <default class="x2">
      <geom mass="0" contype="0" conaffinity="0" group="2"/>
      <motor ctrlrange="0 13"/>
      <site group="5" type="sphere" size="0.01"/>
      <default class="frame">
        <geom type="box" rgba="0.3 0.3 0.32 1"/>
      </default>
      <default class="rotor">
        <geom type="ellipsoid" size=".13 .13 .01" rgba="0.2 0.4 0.9 0.45"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="x2" childclass="x2">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 .02"/>
      <geom name="body" type="ellipsoid" size=".16 .04 .02" pos="0 0 0.02" mass=".325"
        rgba="0.3 0.3 0.32 1"/>
      <geom name="frame1" class="frame" size=".06 .027 .02" pos=".04 0 .02"/>
      <geom name="frame2" class="frame" size=".06 .027 .02" pos=".04 0 .06"/>
      <geom name="frame3" class="frame" size=".05 .027 .02" pos="-.07 0 .065"/>
      <geom name="arm_rear" type="capsule" size="0.008" fromto="-.14 -.18 .05 -.14 .18 .05"
        rgba="0.15 0.15 0.15 1"/>
      <geom name="arm_front" type="capsule" size="0.008" fromto=".14 -.18 .08 .14 .18 .08"
        rgba="0.8 0.2 0.15 1"/>
      <geom name="rotor1" class="rotor" pos="-.14 -.18 .05" mass=".25"/>
      <geom name="rotor2" class="rotor" pos="-.14 .18 .05" mass=".25"/>
      <geom name="rotor3" class="rotor" pos=".14 .18 .08" mass=".25"/>
      <geom name="rotor4" class="rotor" pos=".14 -.18 .08" mass=".25"/>
      <site name="thrust1" pos="-.14 -.18 .05"/>
      <site name="thrust2" pos="-.14 .18 .05"/>
      <site name="thrust3" pos=".14 .18 .08"/>
      <site name="thrust4" pos=".14 -.18 .08"/>
    </body>
  </worldbody>

  <actuator>
    <motor class="x2" name="thrust1" site="thrust1" gear="0 0 1 0 0 -.0201"/>
    <motor class="x2" name="thrust2" site="thrust2" gear="0 0 1 0 0 .0201"/>
    <motor class="x2" name="thrust3" site="thrust3" gear="0 0 1 0 0 -.0201"/>
    <motor class="x2" name="thrust4" site="thrust4" gear="0 0 1 0 0 .0201"/>
  </actuator>

  <!-- Linear rotor drag [N/(m/s)], body axes: the default quadrotor's per-kilogram values
       (0.447, 0.447, 0.871 1/s) times 1.325 kg; see README.md. -->
  <custom>
    <numeric name="rotor_drag" data="0.592 0.592 1.154"/>
  </custom>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="3.2495625 3.2495625 3.2495625 3.2495625"/>
  </keyframe>
</mujoco>
