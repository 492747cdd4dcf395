<!--
  herdsim quadrotor "quad": one ~1.325 kg X-configuration quadrotor (our own model, Apache-2.0).

  Body frame FLU (x forward, y left, z up).  Rotors, numbered around the frame:
    rotor0 front-right (+x, -y)  spins CCW seen from above -> yaw reaction -k_m f
    rotor1 front-left  (+x, +y)  spins CW                  -> yaw reaction +k_m f
    rotor2 rear-left   (-x, +y)  spins CCW                 -> yaw reaction -k_m f
    rotor3 rear-right  (-x, -y)  spins CW                  -> yaw reaction +k_m f
  Diagonal rotors share a yaw sign (menagerie skydio_x2 issue #219 / PR #220).

  There are no actuators: herdsim.envs.quadrotor computes the rotor thrusts in numpy and applies the
  summed body wrench through data.xfrc_applied (site-transmission motors make each step O(N^2)).
  Mass comes from the visual geoms' explicit masses (frame 0.625, arms 4 x 0.05, motors 4 x 0.125);
  the collision box and the rotor discs are massless.  See README.md for the compiled inertia.
-->
<mujoco model="quad">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="quad">
      <geom mass="0"/>
      <site group="5" size="0.005"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0"/>
        <default class="rotor_front">
          <geom type="cylinder" size="0.11 0.003" material="rotor_front"/>
        </default>
        <default class="rotor_rear">
          <geom type="cylinder" size="0.11 0.003" material="rotor_rear"/>
        </default>
        <default class="motor">
          <geom type="cylinder" size="0.02 0.02" mass="0.125" material="motor"/>
        </default>
        <default class="arm">
          <geom type="capsule" size="0.008" mass="0.05" material="frame"/>
        </default>
      </default>
      <!-- Collides with the floor only: contype 0 / conaffinity 1 never pairs two drones. -->
      <default class="collision">
        <geom group="3" type="box" contype="0" conaffinity="1" condim="3" friction="0.8 0.005 0.0001"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.16 0.18 1"/>
    <material name="motor" rgba="0.55 0.55 0.58 1"/>
    <material name="rotor_front" rgba="1.0 0.45 0.05 0.6"/>
    <material name="rotor_rear" rgba="0.1 0.35 0.9 0.6"/>
  </asset>

  <worldbody>
    <body name="quad" pos="0 0 0.07" childclass="quad">
      <freejoint name="root"/>
      <geom name="frame" class="visual" type="box" size="0.09 0.06 0.035" mass="0.625" material="frame"/>
      <geom name="arm0" class="arm" fromto="0.03 -0.03 0.02  0.13 -0.13 0.02"/>
      <geom name="arm1" class="arm" fromto="0.03  0.03 0.02  0.13  0.13 0.02"/>
      <geom name="arm2" class="arm" fromto="-0.03  0.03 0.02 -0.13  0.13 0.02"/>
      <geom name="arm3" class="arm" fromto="-0.03 -0.03 0.02 -0.13 -0.13 0.02"/>
      <geom name="motor0" class="motor" pos=" 0.13 -0.13 0.03"/>
      <geom name="motor1" class="motor" pos=" 0.13  0.13 0.03"/>
      <geom name="motor2" class="motor" pos="-0.13  0.13 0.03"/>
      <geom name="motor3" class="motor" pos="-0.13 -0.13 0.03"/>
      <geom name="prop0" class="rotor_front" pos=" 0.13 -0.13 0.055"/>
      <geom name="prop1" class="rotor_front" pos=" 0.13  0.13 0.055"/>
      <geom name="prop2" class="rotor_rear" pos="-0.13  0.13 0.055"/>
      <geom name="prop3" class="rotor_rear" pos="-0.13 -0.13 0.055"/>
      <geom name="skid_left" class="visual" type="box" size="0.1 0.006 0.006" pos="0 0.07 -0.064"/>
      <geom name="skid_right" class="visual" type="box" size="0.1 0.006 0.006" pos="0 -0.07 -0.064"/>
      <!-- One box covers frame, rotors and skids (z from -0.07 to 0.06). -->
      <geom name="collision" class="collision" size="0.24 0.24 0.065" pos="0 0 -0.005"/>
      <site name="imu" pos="0 0 0"/>
      <site name="rotor0" pos=" 0.13 -0.13 0.055"/>
      <site name="rotor1" pos=" 0.13  0.13 0.055"/>
      <site name="rotor2" pos="-0.13  0.13 0.055"/>
      <site name="rotor3" pos="-0.13 -0.13 0.055"/>
    </body>
  </worldbody>

  <!-- Rotor data read by herdsim.envs.quadrotor (no actuators: thrust is applied in code). -->
  <custom>
    <numeric name="rotor_yaw_sign" data="-1 1 -1 1"/>
    <numeric name="yaw_torque_constant" data="0.0201"/>
  </custom>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="framequat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 1 1 0 0 0"/>
  </keyframe>
</mujoco>
