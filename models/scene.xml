<!--
  Scene: the CCS needle robot, a tissue phantom and a table.

  The tissue phantom fills the workspace x in [0, 0.2] m, y, z in [-0.1, 0.1] m.
  Nothing collides (contact is disabled in ccs_robot.xml and every geom has
  contype = conaffinity = 0).  ccs_mj.model.build_model adds the mocap bodies
  obstacle_0..M-1, target and tip to this scene with MjSpec.
-->
<mujoco model="ccs_scene">
  <include file="ccs_robot.xml"/>

  <statistic center="0 0 0" extent="0.45" meansize="0.01"/>

  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="135" elevation="-25" offwidth="1280" offheight="960"/>
    <quality shadowsize="4096"/>
    <map znear="0.01" zfar="20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.45 0.6 0.75" rgb2="0.05 0.07 0.1" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.22 0.25 0.28"
             rgb2="0.15 0.17 0.2" markrgb="0.6 0.6 0.6" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
    <material name="tissue" rgba="0.95 0.6 0.6 0.18" specular="0.3" shininess="0.4"/>
    <material name="table" rgba="0.55 0.42 0.3 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.3 -0.6 1.2" dir="-0.25 0.5 -1" directional="false" castshadow="true"
           diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="-0.6 0.6 0.8" dir="0.6 -0.6 -0.8" directional="true" castshadow="false"
           diffuse="0.3 0.3 0.3"/>

    <geom name="floor" type="plane" pos="0 0 -0.85" size="0 0 0.05" material="groundplane"
          contype="0" conaffinity="0"/>

    <!-- Table (top surface at z = -0.1, directly under the phantom and the robot). -->
    <body name="table">
      <geom name="table_top" type="box" pos="-0.1 0 -0.115" size="0.38 0.25 0.015" material="table"
            contype="0" conaffinity="0"/>
      <geom name="table_leg_0" type="box" pos="0.24 0.21 -0.49" size="0.02 0.02 0.36" material="table"
            contype="0" conaffinity="0"/>
      <geom name="table_leg_1" type="box" pos="0.24 -0.21 -0.49" size="0.02 0.02 0.36" material="table"
            contype="0" conaffinity="0"/>
      <geom name="table_leg_2" type="box" pos="-0.44 0.21 -0.49" size="0.02 0.02 0.36" material="table"
            contype="0" conaffinity="0"/>
      <geom name="table_leg_3" type="box" pos="-0.44 -0.21 -0.49" size="0.02 0.02 0.36" material="table"
            contype="0" conaffinity="0"/>
    </body>

    <!-- Translucent tissue phantom filling the workspace. -->
    <body name="tissue">
      <geom name="tissue_phantom" type="box" pos="0.1 0 0" size="0.1 0.1 0.1" material="tissue"
            contype="0" conaffinity="0" group="1"/>
    </body>

    <!-- Cameras framing the workspace (x in [0, 0.2] m) and the robot nose. -->
    <camera name="iso" pos="0.42 -0.45 0.28" xyaxes="0.7150 0.6991 0 -0.3169 0.3241 0.8914" fovy="45"/>
    <camera name="side" pos="0.05 -0.62 0" xyaxes="1 0 0 0 0 1" fovy="40"/>
    <camera name="top" pos="0.05 0 0.62" xyaxes="1 0 0 0 1 0" fovy="40"/>
  </worldbody>
</mujoco>
