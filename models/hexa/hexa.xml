<!--
  quadmpc hexa: a hexarotor with the parameters of the AscTec Firefly model of the RotorS
  simulator (ETH Zurich ASL, rotors_description/urdf/firefly.xacro): 1.5 kg, six rotors on a
  0.215 m radius, alternating spin. Every number is explained in README.md next to this file.

  Frames: body x forward, y left, z up; the origin is the centre of mass. Rotors numbered as
  RotorS's motor_number + 1, counter-clockwise from the front left seen from above:
  1 front left CCW, 2 left CW, 3 rear left CCW, 4 rear right CW, 5 right CCW, 6 front right CW.

  Requires MuJoCo 4.0.1 or later.
-->
<mujoco model="hexa">
  <compiler autolimits="true"/>

  <option timestep="0.001" integrator="RK4"/>

  <default>
    <default class="hexa">
      <geom mass="0" contype="0" conaffinity="0" group="2"/>
      <motor ctrlrange="0 6.0032"/>
      <site group="5" type="sphere" size="0.01"/>
      <default class="arm">
        <geom type="capsule" size="0.008" rgba="0.15 0.15 0.15 1"/>
        <default class="arm_front">
          <geom rgba="0.8 0.2 0.15 1"/>
        </default>
      </default>
      <default class="rotor">
        <geom type="cylinder" size="0.1 0.003"/>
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
    <body name="hexa" childclass="hexa">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.5" diaginertia="0.0347563 0.0458929 0.0806492"/>
      <site name="imu" pos="0 0 0"/>
      <geom name="frame" type="box" size="0.05 0.05 0.08" rgba="0.85 0.85 0.85 1"/>
      <geom name="arm1" class="arm_front" fromto="0 0 0.037 0.186195462 0.1075 0.037"/>
      <geom name="arm2" class="arm" fromto="0 0 0.037 0 0.215 0.037"/>
      <geom name="arm3" class="arm" fromto="0 0 0.037 -0.186195462 0.1075 0.037"/>
      <geom name="arm4" class="arm" fromto="0 0 0.037 -0.186195462 -0.1075 0.037"/>
      <geom name="arm5" class="arm" fromto="0 0 0.037 0 -0.215 0.037"/>
      <geom name="arm6" class="arm_front" fromto="0 0 0.037 0.186195462 -0.1075 0.037"/>
      <geom name="rotor1" class="rotor_ccw" pos="0.186195462 0.1075 0.04"/>
      <geom name="rotor2" class="rotor_cw" pos="0 0.215 0.04"/>
      <geom name="rotor3" class="rotor_ccw" pos="-0.186195462 0.1075 0.04"/>
      <geom name="rotor4" class="rotor_cw" pos="-0.186195462 -0.1075 0.04"/>
      <geom name="rotor5" class="rotor_ccw" pos="0 -0.215 0.04"/>
      <geom name="rotor6" class="rotor_cw" pos="0.186195462 -0.1075 0.04"/>
      <site name="thrust1" pos="0.186195462 0.1075 0.037"/>
      <site name="thrust2" pos="0 0.215 0.037"/>
      <site name="thrust3" pos="-0.186195462 0.1075 0.037"/>
      <site name="thrust4" pos="-0.186195462 -0.1075 0.037"/>
      <site name="thrust5" pos="0 -0.215 0.037"/>
      <site name="thrust6" pos="0.186195462 -0.1075 0.037"/>
    </body>
  </worldbody>

  <actuator>
    <motor class="hexa" name="thrust1" site="thrust1" gear="0 0 1 0 0 -0.016"/>
    <motor class="hexa" name="thrust2" site="thrust2" gear="0 0 1 0 0 0.016"/>
    <motor class="hexa" name="thrust3" site="thrust3" gear="0 0 1 0 0 -0.016"/>
    <motor class="hexa" name="thrust4" site="thrust4" gear="0 0 1 0 0 0.016"/>
    <motor class="hexa" name="thrust5" site="thrust5" gear="0 0 1 0 0 -0.016"/>
    <motor class="hexa" name="thrust6" site="thrust6" gear="0 0 1 0 0 0.016"/>
  </actuator>

  <!-- Linear rotor drag [N/(m/s)], body axes: the default quadrotor's per-kilogram values
       (0.447, 0.447, 0.871 1/s) times 1.5 kg; see README.md. -->
  <custom>
    <numeric name="rotor_drag" data="0.6705 0.6705 1.3065"/>
  </custom>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0"
      ctrl="2.4525 2.4525 2.4525 2.4525 2.4525 2.4525"/>
  </keyframe>
</mujoco>
