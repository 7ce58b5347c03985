<!-- Stack: put cube A (red, 4 cm) on cube B (green, 5 cm). Sizes and masses as robosuite's Stack. -->
<mujoco model="stack">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <worldbody>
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
  </worldbody>
</mujoco>
