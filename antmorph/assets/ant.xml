<!--
  MuJoCo port of pybullet's AntBulletEnv-v0 quadruped (pybullet_data/mjcf/ant.xml as pybullet
  really simulates it; see docs/port.md for every deviation and its measured effect).

  Geometry is the pybullet file's, unchanged. What differs from that file, and why:
    * density 1000 (pybullet hard-codes it; the file's 5.0 is ignored): 182.18 kg in total;
    * no armature, no damping (pybullet drops both);
    * a free joint on the torso and a floor (pybullet adds both outside the file);
    * motors in pybullet's action order (hip_1, ankle_1, ..., ankle_4) with gear 250 =
      power 2.5 x power_coef 100; ctrl is clipped to [-1, 1] like pybullet's apply_action;
      the ankles get 250/√2 and an armature set in antmorph.morphology.build, which together
      reproduce the dynamics of pybullet's unnormalised ankle axes;
    * 4 Euler substeps of 0.004125 s per control step, gravity 9.8;
    * friction 1.2 on both sides of every contact (Bullet multiplies 1.5 x 0.8, MuJoCo takes
      the max), margin 0, no self-collision (Bullet's OR filter rule is MuJoCo's rule).
  The ankle capsules (*_ankle_geom) are the morphology parameters: antmorph.morphology edits
  their fromto through mujoco.MjSpec.
-->
<mujoco model="antbullet">
  <compiler angle="degree" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.004125" gravity="0 0 -9.8" integrator="Euler" cone="elliptic"/>

  <default>
    <joint armature="0" damping="0" limited="true" solreflimit="0.008 1" margin="0.0001"/>
    <geom type="capsule" size="0.08" density="1000" contype="1" conaffinity="0" condim="3"
          friction="1.2 0 0" margin="0" rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="250"/>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" conaffinity="1" rgba="0.3 0.4 0.5 1"/>
    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso_geom" type="sphere" size="0.25"/>
      <body name="front_left_leg">
        <geom name="aux_1_geom" fromto="0 0 0 0.2 0.2 0"/>
        <body name="aux_1" pos="0.2 0.2 0">
          <joint name="hip_1" type="hinge" axis="0 0 1" range="-40 40"/>
          <geom name="left_leg_geom" fromto="0 0 0 0.2 0.2 0"/>
          <body name="front_left_foot" pos="0.2 0.2 0">
            <joint name="ankle_1" type="hinge" axis="-1 1 0" range="30 100"/>
            <geom name="left_ankle_geom" fromto="0 0 0 0.4 0.4 0"/>
          </body>
        </body>
      </body>
      <body name="front_right_leg">
        <geom name="aux_2_geom" fromto="0 0 0 -0.2 0.2 0"/>
        <body name="aux_2" pos="-0.2 0.2 0">
          <joint name="hip_2" type="hinge" axis="0 0 1" range="-40 40"/>
          <geom name="right_leg_geom" fromto="0 0 0 -0.2 0.2 0"/>
          <body name="front_right_foot" pos="-0.2 0.2 0">
            <joint name="ankle_2" type="hinge" axis="1 1 0" range="-100 -30"/>
            <geom name="right_ankle_geom" fromto="0 0 0 -0.4 0.4 0"/>
          </body>
        </body>
      </body>
      <body name="left_back_leg">
        <geom name="aux_3_geom" fromto="0 0 0 -0.2 -0.2 0"/>
        <body name="aux_3" pos="-0.2 -0.2 0">
          <joint name="hip_3" type="hinge" axis="0 0 1" range="-40 40"/>
          <geom name="back_leg_geom" fromto="0 0 0 -0.2 -0.2 0"/>
          <body name="left_back_foot" pos="-0.2 -0.2 0">
            <joint name="ankle_3" type="hinge" axis="-1 1 0" range="-100 -30"/>
            <geom name="third_ankle_geom" fromto="0 0 0 -0.4 -0.4 0"/>
          </body>
        </body>
      </body>
      <body name="right_back_leg">
        <geom name="aux_4_geom" fromto="0 0 0 0.2 -0.2 0"/>
        <body name="aux_4" pos="0.2 -0.2 0">
          <joint name="hip_4" type="hinge" axis="0 0 1" range="-40 40"/>
          <geom name="rightback_leg_geom" fromto="0 0 0 0.2 -0.2 0"/>
          <body name="right_back_foot" pos="0.2 -0.2 0">
            <joint name="ankle_4" type="hinge" axis="1 1 0" range="30 100"/>
            <geom name="fourth_ankle_geom" fromto="0 0 0 0.4 -0.4 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="hip_1" joint="hip_1"/>
    <motor name="ankle_1" joint="ankle_1" gear="176.7767"/>
    <motor name="hip_2" joint="hip_2"/>
    <motor name="ankle_2" joint="ankle_2" gear="176.7767"/>
    <motor name="hip_3" joint="hip_3"/>
    <motor name="ankle_3" joint="ankle_3" gear="176.7767"/>
    <motor name="hip_4" joint="hip_4"/>
    <motor name="ankle_4" joint="ankle_4" gear="176.7767"/>
  </actuator>
</mujoco>
