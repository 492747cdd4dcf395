<!--
  herdsim arena: floor, lights, cameras and a fast visual preset.  It holds no drones: the N-drone scene
  is composed in code (herdsim.envs.quadrotor.build_model), attaching assets/quad/quad.xml N times under
  the prefixes drone_0/ ... drone_<N-1>/.

  Floor contacts: the floor has contype 1, each drone's single collision box contype 0 / conaffinity 1,
  so drones touch the floor but never each other.  Cameras are fixed in the world; tracking the swarm is
  done from code by writing model.cam_pos / model.cam_quat of "top" or "chase" (see envs/rendering.py).
-->
<mujoco model="herdsim_arena">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler"/>
  <statistic center="0 0 2" extent="40"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="120" elevation="-25"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.01" zfar="500"/>
    <rgba haze="0.75 0.8 0.85 1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.32 0.36 0.4" rgb2="0.28 0.31 0.35" mark="edge" markrgb="0.5 0.55 0.6"/>
    <material name="floor" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 50" dir="0.3 0.2 -1"
           diffuse="0.6 0.6 0.6" specular="0 0 0"/>
    <geom name="floor" type="plane" size="0 0 1" material="floor" contype="1" conaffinity="0"
          condim="3" friction="0.8 0.005 0.0001"/>
    <camera name="top" pos="0 0 60" quat="1 0 0 0" fovy="60"/>
    <camera name="chase" pos="-30 -30 22" xyaxes="1 -1 0 0.45 0.45 1" fovy="50"/>
  </worldbody>
</mujoco>
