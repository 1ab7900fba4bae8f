<!--
  mjx_quad quadruped: a Unitree A1-sized robot built from primitive geoms only (no meshes, nothing
  fetched at run time). Dimensions, masses, joint ranges and the standing pose follow the public A1
  model (see README, "Robot"). Scenes (ground, walls, obstacles) are added around it by
  mjx_quad/envs/scenes.py.

  Collision filtering (contype / conaffinity bits):
    bit 1 (value 1): ground (plane or heightfield). Only the feet have affinity for it, the usual
                     feet-only ground contact of MJX quadruped recipes (cheap, stable).
    bit 2 (value 2): obstacles. Every robot collision geom has affinity for it, so the trunk,
                     thighs, calves and feet can all touch obstacles.
    bit 3 (value 4): side walls. The trunk and thighs (the widest parts) touch them.
  Obstacles and walls never collide with the ground or with each other. The trunk collides as a
  capsule (2 contact points against a box or plane instead of a box's 8); its box is visual only.

  Torques are computed in JAX by the PD law of mjx_quad/envs/robot.py each physics substep and
  applied through plain motors (gear 1), whose ctrlrange is the real motor's torque limit.
-->
<mujoco model="mjx_quad">
  <compiler angle="radian" autolimits="true"/>

  <!-- Playground's Go1 recipe: 4 ms steps, one Newton iteration with a short line search. -->
  <option timestep="0.004" iterations="1" ls_iterations="5">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <default class="robot">
      <joint armature="0.01" damping="0" frictionloss="0"/>
      <geom contype="0" conaffinity="2" condim="3" friction="0.8 0.02 0.01" material="robot"/>
      <motor ctrlrange="-33.5 33.5"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.803 0.803"/>
      </default>
      <default class="hip">
        <joint axis="0 1 0" range="-1.047 4.189"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.697 -0.916"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="thigh_geom">
        <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.2" conaffinity="6"/>
      </default>
      <default class="calf_geom">
        <geom type="capsule" size="0.013" fromto="0 0 0 0 0 -0.19"/>
      </default>
      <default class="foot_geom">
        <geom type="sphere" size="0.02" pos="0 0 -0.2" conaffinity="3" material="foot"/>
      </default>
    </default>
  </default>

  <asset>
    <!-- mjx.ray fails on models without a material; every model carries these. -->
    <material name="robot" rgba="0.25 0.27 0.3 1"/>
    <material name="foot" rgba="0.1 0.1 0.1 1"/>
  </asset>

  <worldbody>
    <body name="trunk" pos="0 0 0.32" childclass="robot">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="4.713" diaginertia="0.0168 0.0566 0.0647"/>
      <geom name="trunk" type="capsule" size="0.057" fromto="-0.068 0 0 0.068 0 0" conaffinity="6"/>
      <geom name="trunk_visual" class="visual" type="box" size="0.125 0.04 0.057"/>
      <!-- Forward depth camera: 0.2309 m ahead of the trunk origin at trunk height, looking along
           trunk +x (MuJoCo cameras look along their local -z; +x right, +y up). -->
      <camera name="depth" pos="0.2309 0 0" xyaxes="0 -1 0 0 0 1" fovy="60"/>
      <site name="imu" pos="0 0 0"/>

      <body name="FR_hip" pos="0.183 -0.047 0">
        <inertial pos="0 0 0" mass="0.696" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="FR_abduction" class="abduction"/>
        <body name="FR_thigh" pos="0 -0.08505 0">
          <inertial pos="0 0 -0.027" mass="1.013" diaginertia="0.005529 0.005139 0.001367"/>
          <joint name="FR_hip" class="hip"/>
          <geom name="FR_thigh" class="thigh_geom"/>
          <body name="FR_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.226" diaginertia="0.002997 0.003014 0.0000324"/>
            <joint name="FR_knee" class="knee"/>
            <geom name="FR_calf" class="calf_geom"/>
            <geom name="FR_foot" class="foot_geom"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.183 0.047 0">
        <inertial pos="0 0 0" mass="0.696" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="FL_abduction" class="abduction"/>
        <body name="FL_thigh" pos="0 0.08505 0">
          <inertial pos="0 0 -0.027" mass="1.013" diaginertia="0.005529 0.005139 0.001367"/>
          <joint name="FL_hip" class="hip"/>
          <geom name="FL_thigh" class="thigh_geom"/>
          <body name="FL_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.226" diaginertia="0.002997 0.003014 0.0000324"/>
            <joint name="FL_knee" class="knee"/>
            <geom name="FL_calf" class="calf_geom"/>
            <geom name="FL_foot" class="foot_geom"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.183 -0.047 0">
        <inertial pos="0 0 0" mass="0.696" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="RR_abduction" class="abduction"/>
        <body name="RR_thigh" pos="0 -0.08505 0">
          <inertial pos="0 0 -0.027" mass="1.013" diaginertia="0.005529 0.005139 0.001367"/>
          <joint name="RR_hip" class="hip"/>
          <geom name="RR_thigh" class="thigh_geom"/>
          <body name="RR_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.226" diaginertia="0.002997 0.003014 0.0000324"/>
            <joint name="RR_knee" class="knee"/>
            <geom name="RR_calf" class="calf_geom"/>
            <geom name="RR_foot" class="foot_geom"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.183 0.047 0">
        <inertial pos="0 0 0" mass="0.696" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="RL_abduction" class="abduction"/>
        <body name="RL_thigh" pos="0 0.08505 0">
          <inertial pos="0 0 -0.027" mass="1.013" diaginertia="0.005529 0.005139 0.001367"/>
          <joint name="RL_hip" class="hip"/>
          <geom name="RL_thigh" class="thigh_geom"/>
          <body name="RL_calf" pos="0 0 -0.2">
            <inertial pos="0 0 -0.1" mass="0.226" diaginertia="0.002997 0.003014 0.0000324"/>
            <joint name="RL_knee" class="knee"/>
            <geom name="RL_calf" class="calf_geom"/>
            <geom name="RL_foot" class="foot_geom"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_abduction" joint="FR_abduction" class="robot"/>
    <motor name="FR_hip" joint="FR_hip" class="robot"/>
    <motor name="FR_knee" joint="FR_knee" class="robot"/>
    <motor name="FL_abduction" joint="FL_abduction" class="robot"/>
    <motor name="FL_hip" joint="FL_hip" class="robot"/>
    <motor name="FL_knee" joint="FL_knee" class="robot"/>
    <motor name="RR_abduction" joint="RR_abduction" class="robot"/>
    <motor name="RR_hip" joint="RR_hip" class="robot"/>
    <motor name="RR_knee" joint="RR_knee" class="robot"/>
    <motor name="RL_abduction" joint="RL_abduction" class="robot"/>
    <motor name="RL_hip" joint="RL_hip" class="robot"/>
    <motor name="RL_knee" joint="RL_knee" class="robot"/>
  </actuator>
</mujoco>
