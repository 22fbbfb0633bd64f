<mujoco model="X2-like test vehicle">
  <compiler autolimits="true" assetdir="assets"/>

  <option timestep="0.01" density="1.225" viscosity="1.8e-5"/>

  <default>
    <default class="x2">
      <geom mass="0"/>
      <motor ctrlrange="0 11"/>
      <mesh scale="0.01 0.01 0.01"/>
      <default class="visual">
        <geom group="2" type="mesh" contype="0" conaffinity="0"/>
      </default>
      <default class="collision">
        <geom group="3" type="box"/>
        <default class="rotor">
          <geom type="ellipsoid" size=".11 .11 .01"/>
        </default>
      </default>
      <site group="5"/>
    </default>
  </default>

  <asset>
    <texture type="2d" file="body_texture.png"/>
    <material name="body_mat" texture="body_texture"/>
    <material name="invisible" rgba="0 0 0 0"/>
    <mesh class="x2" file="body_lowpoly.obj"/>
  </asset>

  <worldbody>
    <light name="spotlight" mode="targetbodycom" target="x2like" pos="0 -1 2"/>
    <body name="x2like" pos="0 0 0.1" childclass="x2">
      <freejoint/>
      <camera name="track" pos="-1 0 .5" xyaxes="0 -1 0 1 0 2" mode="trackcom"/>
      <site name="imu" pos="0 0 .02"/>
      <geom material="body_mat" mesh="body_lowpoly" class="visual" quat="1 0 0 0"/>
      <geom class="collision" size=".05 .025 .02" pos=".03 0 .02"/>
      <geom class="collision" size=".04 .025 .02" pos="-.06 0 .05"/>
      <geom name="rotor1" class="rotor" pos="-.12 -.16 .04" mass=".2"/>
      <geom name="rotor2" class="rotor" pos="-.12 .16 .04" mass=".2"/>
      <geom name="rotor3" class="rotor" pos=".12 .16 .07" mass=".2"/>
      <geom name="rotor4" class="rotor" pos=".12 -.16 .07" mass=".2"/>
      <geom size=".14 .04 .02" pos="0 0 0.02" type="ellipsoid" mass=".3" class="visual" material="invisible"/>
      <site name="thrust1" pos="-.12 -.16 .04"/>
      <site name="thrust2" pos="-.12 .16 .04"/>
      <site name="thrust3" pos=".12 .16 .07"/>
      <site name="thrust4" pos=".12 -.16 .07"/>
    </body>
  </worldbody>

  <actuator>
    <motor class="x2" name="thrust1" site="thrust1" gear="0 0 1 0 0 -.018"/>
    <motor class="x2" name="thrust2" site="thrust2" gear="0 0 1 0 0  .018"/>
    <motor class="x2" name="thrust3" site="thrust3" gear="0 0 1 0 0 -.018"/>
    <motor class="x2" name="thrust4" site="thrust4" gear="0 0 1 0 0  .018"/>
  </actuator>

  <keyframe>
    <key name="hover" qpos="0 0 .3 1 0 0 0" ctrl="2.69775 2.69775 2.69775 2.69775"/>
  </keyframe>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
