<!--
  mjx_setup biped: 12-DoF torque-controlled 3D biped (about 39 kg, 1.2 m tall).

  Per leg: hip_x (roll), hip_y (pitch), hip_z (yaw), knee (pitch), ankle_x (roll), ankle_y (pitch).
  Joint order in qpos / actuators: right leg, then left leg, each in the order above.

  Contacts: each foot carries four small spheres (r = 2 cm) at the sole's corners. They are the
  only geoms that collide (contype 1 vs. terrain conaffinity 1), and they double as the paper's four
  Boolean contact points per foot. All other geoms are visual / inertial only (contype 0).

  Terrain: one heightfield "terrain". Its size and resolution are set in code
  (mjx_setup/robot.py, from a terrain.GridSpec) and its data per env inside jit.

  Solver settings (measured on the 2-core CPU, MJX jax impl, 256 envs; see README "Physics settings"):
  Newton, iterations 3, ls_iterations 3, pyramidal cone, Euler with eulerdamp disabled,
  timestep 1/120 s (the paper's 120 Hz). Joint armature keeps the light feet stable at that step.
-->
<mujoco model="mjx_setup_biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.008333333333333333" iterations="3" ls_iterations="3" cone="pyramidal"
          solver="Newton" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>

  <custom>
    <!-- MJX only: keep the 16 deepest of the up-to-32 sphere-heightfield contacts (2 per sole
         sphere; a sphere on a cell edge needs 2, on a face 1). Halves the constraint rows. -->
    <numeric name="max_contact_points" data="16"/>
  </custom>

  <default>
    <joint damping="1.0" armature="0.02" limited="true"/>
    <geom contype="0" conaffinity="0" rgba="0.75 0.6 0.5 1" material="body"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
    <default class="foot_contact">
      <geom type="sphere" size="0.02" contype="1" conaffinity="0" condim="3" friction="1.0 0.02 0.01"
            solref="0.02 1" rgba="0.2 0.2 0.2 1" mass="0.05"/>
    </default>
  </default>

  <asset>
    <!-- mjx.ray needs at least one material in the model. -->
    <material name="body" rgba="0.75 0.6 0.5 1" specular="0.2"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.5 0.55" rgb2="0.35 0.4 0.45"
             width="256" height="256"/>
    <material name="terrain" texture="grid" texrepeat="40 8" texuniform="false" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.1 0.15 0.25"
             width="256" height="256"/>
    <hfield name="terrain" nrow="2" ncol="2" size="1 1 1 1"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.2 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="terrain" type="hfield" hfield="terrain" group="2" contype="0" conaffinity="1" condim="3"
          friction="1.0 0.02 0.01" material="terrain" margin="0" gap="0"/>

    <body name="torso" pos="0 0 1.0">
      <freejoint name="root"/>
      <site name="camera" pos="0.05 0 0.15" size="0.01"/>
      <geom name="torso" type="box" size="0.1 0.15 0.2" pos="0 0 0.1" mass="20"/>
      <geom name="pelvis" type="box" size="0.08 0.14 0.05" pos="0 0 -0.12" mass="4"/>

      <!-- right leg -->
      <body name="right_thigh" pos="0 -0.1 -0.15">
        <joint name="right_hip_x" axis="1 0 0" range="-0.6 0.4"/>
        <joint name="right_hip_y" axis="0 1 0" range="-2.0 0.8"/>
        <joint name="right_hip_z" axis="0 0 1" range="-0.6 0.6"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.055" mass="5"/>
        <body name="right_shin" pos="0 0 -0.4">
          <joint name="right_knee" axis="0 1 0" range="0 2.4"/>
          <geom name="right_shin" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.045" mass="3"/>
          <body name="right_foot" pos="0 0 -0.43">
            <joint name="right_ankle_x" axis="1 0 0" range="-0.5 0.5"/>
            <joint name="right_ankle_y" axis="0 1 0" range="-1.0 1.0"/>
            <geom name="right_foot" type="box" size="0.1 0.05 0.015" pos="0.04 0 -0.005" mass="1"/>
            <geom name="right_toe_r" class="foot_contact" pos="0.14 -0.045 -0.02"/>
            <geom name="right_toe_l" class="foot_contact" pos="0.14 0.045 -0.02"/>
            <geom name="right_heel_r" class="foot_contact" pos="-0.06 -0.045 -0.02"/>
            <geom name="right_heel_l" class="foot_contact" pos="-0.06 0.045 -0.02"/>
          </body>
        </body>
      </body>

      <!-- left leg -->
      <body name="left_thigh" pos="0 0.1 -0.15">
        <joint name="left_hip_x" axis="1 0 0" range="-0.4 0.6"/>
        <joint name="left_hip_y" axis="0 1 0" range="-2.0 0.8"/>
        <joint name="left_hip_z" axis="0 0 1" range="-0.6 0.6"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.055" mass="5"/>
        <body name="left_shin" pos="0 0 -0.4">
          <joint name="left_knee" axis="0 1 0" range="0 2.4"/>
          <geom name="left_shin" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.045" mass="3"/>
          <body name="left_foot" pos="0 0 -0.43">
            <joint name="left_ankle_x" axis="1 0 0" range="-0.5 0.5"/>
            <joint name="left_ankle_y" axis="0 1 0" range="-1.0 1.0"/>
            <geom name="left_foot" type="box" size="0.1 0.05 0.015" pos="0.04 0 -0.005" mass="1"/>
            <geom name="left_toe_r" class="foot_contact" pos="0.14 -0.045 -0.02"/>
            <geom name="left_toe_l" class="foot_contact" pos="0.14 0.045 -0.02"/>
            <geom name="left_heel_r" class="foot_contact" pos="-0.06 -0.045 -0.02"/>
            <geom name="left_heel_l" class="foot_contact" pos="-0.06 0.045 -0.02"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Torque limits (N m) = gear, actions in [-1, 1]. Roughly human-scale leg torques. -->
    <motor name="right_hip_x" joint="right_hip_x" gear="150"/>
    <motor name="right_hip_y" joint="right_hip_y" gear="200"/>
    <motor name="right_hip_z" joint="right_hip_z" gear="80"/>
    <motor name="right_knee" joint="right_knee" gear="200"/>
    <motor name="right_ankle_x" joint="right_ankle_x" gear="60"/>
    <motor name="right_ankle_y" joint="right_ankle_y" gear="120"/>
    <motor name="left_hip_x" joint="left_hip_x" gear="150"/>
    <motor name="left_hip_y" joint="left_hip_y" gear="200"/>
    <motor name="left_hip_z" joint="left_hip_z" gear="80"/>
    <motor name="left_knee" joint="left_knee" gear="200"/>
    <motor name="left_ankle_x" joint="left_ankle_x" gear="60"/>
    <motor name="left_ankle_y" joint="left_ankle_y" gear="120"/>
  </actuator>
</mujoco>
