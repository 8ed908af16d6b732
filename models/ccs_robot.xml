<!--
  CCS steerable-needle insertion robot (Menagerie style).

  World frame = the needle model's frame in metres: the needle entry point is the
  origin, insertion goes along +x, z is up.  The robot sits behind the tissue (x < 0).

  Kinematic chain (all joints act along / about the needle axis, the world x axis):
    rail (static)
      cannula_carriage   slide  cannula_translation  s      0 .. 0.21 m
        stylet_carriage  slide  stylet_translation   delta  0 .. 0.008 m (relative)
          rotation_stage hinge  stylet_rotation      theta  unlimited

  Masses, armature (reflected motor inertia), damping and friction are explained in
  README.md.  All values SI.
-->
<mujoco model="ccs_robot">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>

  <option timestep="0.001" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="ccs">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
      <joint damping="0" frictionloss="0" armature="0"/>
      <!-- Position servo with an integrator activation, see controllers/pd.py.
           gainprm / biasprm are overwritten by controllers.pd.apply_gains. -->
      <general dyntype="integrator" gaintype="fixed" biastype="affine" actlimited="false"
               forcelimited="true"/>
      <default class="slide">
        <joint type="slide" axis="1 0 0" limited="true"/>
      </default>
      <default class="hinge">
        <joint type="hinge" axis="1 0 0" limited="false"/>
      </default>
      <default class="frame">
        <geom rgba="0.25 0.27 0.3 1"/>
      </default>
      <default class="carriage">
        <geom rgba="0.75 0.77 0.8 1"/>
      </default>
      <default class="motor">
        <geom type="cylinder" rgba="0.1 0.1 0.12 1"/>
      </default>
      <default class="needle">
        <geom type="cylinder" rgba="0.85 0.85 0.9 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Static base: pedestal on the table (table top at z = -0.1) and a linear rail. -->
    <body name="rail" childclass="ccs">
      <geom name="rail_pedestal" class="frame" type="box" pos="-0.19 0 -0.085" size="0.17 0.035 0.015"/>
      <geom name="rail_beam" class="frame" type="box" pos="-0.19 0 -0.06" size="0.17 0.012 0.01"/>
      <geom name="rail_end_front" class="frame" type="box" pos="-0.015 0 -0.045" size="0.005 0.02 0.03"/>
      <geom name="rail_end_back" class="frame" type="box" pos="-0.365 0 -0.045" size="0.005 0.02 0.03"/>
      <geom name="cannula_motor" class="motor" pos="-0.39 0 -0.045" size="0.014 0.02" quat="0.7071068 0 0.7071068 0"/>

      <!-- Cannula carriage: at s = 0 the cannula tip is 2 mm behind the entry point. -->
      <body name="cannula_carriage" pos="-0.33 0 0">
        <inertial pos="0 0 -0.025" mass="0.5" diaginertia="2.0e-4 2.5e-4 2.5e-4"/>
        <joint name="cannula_translation" class="slide" range="0 0.21"
               armature="3.158" damping="2.0" frictionloss="0.5"/>
        <geom name="cannula_carriage_block" class="carriage" type="box" pos="0 0 -0.035" size="0.025 0.03 0.015"/>
        <geom name="cannula_carriage_post" class="carriage" type="box" pos="0.018 0 -0.012" size="0.007 0.012 0.012"/>
        <geom name="cannula_tube" class="needle" fromto="0.018 0 0 0.328 0 0" size="0.0006"/>

        <!-- Stylet carriage rides on the cannula carriage (steering offset delta). -->
        <body name="stylet_carriage" pos="-0.01 0 0">
          <inertial pos="0 0 -0.012" mass="0.15" diaginertia="3.0e-5 4.0e-5 4.0e-5"/>
          <joint name="stylet_translation" class="slide" range="0 0.008"
                 armature="2.467" damping="1.0" frictionloss="0.2"/>
          <geom name="stylet_carriage_block" class="carriage" type="box" pos="0 0 -0.012" size="0.012 0.02 0.008"/>
          <geom name="stylet_motor" class="motor" pos="-0.006 0 0.022" size="0.008 0.012"
                quat="0.7071068 0 0.7071068 0"/>

          <!-- Stylet rotation stage: a pulley disc on the needle axis (theta). -->
          <body name="rotation_stage">
            <inertial pos="0 0 0" mass="0.05" diaginertia="5.625e-6 3.2e-6 3.2e-6"/>
            <joint name="stylet_rotation" class="hinge"
                   armature="2.56e-4" damping="1.0e-4" frictionloss="0.002"/>
            <geom name="rotation_stage_disc" class="carriage" pos="0.008 0 0" size="0.015 0.003"
                  type="cylinder" quat="0.7071068 0 0.7071068 0" rgba="0.8 0.55 0.2 1"/>
            <geom name="rotation_stage_marker" class="frame" type="box" pos="0.008 0 -0.013" size="0.0035 0.002 0.002"
                  rgba="0.9 0.1 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl is the servo's reference velocity (controllers/pd.py), so ctrlrange is each slide's
         rate limit: 10 mm/s for the cannula, 25 mm/s for the stylet (read by ccs_mj.robot.plant). -->
    <general class="ccs" name="cannula_translation" joint="cannula_translation" forcerange="-50 50"
             ctrlrange="-0.01 0.01" gainprm="1" biasprm="0 -1 0"/>
    <general class="ccs" name="stylet_translation" joint="stylet_translation" forcerange="-20 20"
             ctrlrange="-0.025 0.025" gainprm="1" biasprm="0 -1 0"/>
    <general class="ccs" name="stylet_rotation" joint="stylet_rotation" forcerange="-0.5 0.5"
             gainprm="1" biasprm="0 -1 0"/>
  </actuator>

  <sensor>
    <jointpos name="cannula_translation_pos" joint="cannula_translation"/>
    <jointpos name="stylet_translation_pos" joint="stylet_translation"/>
    <jointpos name="stylet_rotation_pos" joint="stylet_rotation"/>
    <jointvel name="cannula_translation_vel" joint="cannula_translation"/>
    <jointvel name="stylet_translation_vel" joint="stylet_translation"/>
    <jointvel name="stylet_rotation_vel" joint="stylet_rotation"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0" qvel="0 0 0" act="0 0 0" ctrl="0 0 0"/>
  </keyframe>
</mujoco>
