<!-- StackThree: cube A (red, 4 cm) on cube B (green, 5 cm), then cube C (blue, 4 cm) on A. MimicGen's StackThree
     is robosuite's Stack with a third cube: the same table (0.8 x 0.8 m, top at z = 0.80, centred at the origin),
     the Panda's base at (-0.56, 0, 0.912), cubes of density 1000 and friction (1, 0.005, 0.0001). -->
<mujoco model="stack_three">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <worldbody>
    <geom name="table" type="box" pos="0 0 0.775" size="0.4 0.4 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <geom name="table_leg1" type="cylinder" pos="0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg2" type="cylinder" pos="-0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg3" type="cylinder" pos="0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg4" type="cylinder" pos="-0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <body name="cubeA" pos="0 0.1 0.82">
      <freejoint name="cubeA_joint"/>
      <geom name="cubeA_g" type="box" size="0.02 0.02 0.02" density="1000" rgba="0.85 0.15 0.15 1"
            friction="1 0.005 0.0001" condim="4"/>
    </body>
    <body name="cubeB" pos="0 -0.1 0.825">
      <freejoint name="cubeB_joint"/>
      <geom name="cubeB_g" type="box" size="0.025 0.025 0.025" density="1000" rgba="0.15 0.7 0.2 1"
            friction="1 0.005 0.0001" condim="4"/>
    </body>
    <body name="cubeC" pos="0.1 0 0.82">
      <freejoint name="cubeC_joint"/>
      <geom name="cubeC_g" type="box" size="0.02 0.02 0.02" density="1000" rgba="0.15 0.3 0.85 1"
            friction="1 0.005 0.0001" condim="4"/>
    </body>
  </worldbody>
</mujoco>
