<!-- Shared scene parts: physics options, table, floor, lights. Table top at z = 0.8 m (robosuite's convention). -->
<mujocoinclude>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <size memory="8M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.32" rgb2="0.3 0.33 0.37" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba="0.55 0.45 0.35 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="grid" contype="1" conaffinity="1"/>
    <geom name="table" type="box" pos="0 0 0.775" size="0.45 0.6 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <camera name="agentview" pos="0.75 0 1.45" xyaxes="0 1 0 -0.5 0 0.866" fovy="45"/>
    <camera name="frontview" pos="1.4 0 1.3" xyaxes="0 1 0 -0.3 0 0.95" fovy="45"/>
  </worldbody>
</mujocoinclude>
