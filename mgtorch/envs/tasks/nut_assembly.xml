<!-- NutAssembly (robosuite's NutAssembly, MimicGen's NutAssembly_D0): the square nut goes on the square peg and the
     round nut on the round peg. The scene is Square's (pegs_arena.xml: the table at z 0.82, both pegs, the square
     nut) plus robosuite's round nut: an octagonal ring of eight 0.0225 x 0.045 x 0.02 m boxes centred 0.04245 m
     from its axis (inner opening about 0.031 m in radius against the round peg's 0.02 m: 11 mm of clearance),
     with the square nut's 0.0505 x 0.03175 m handle at local x 0.06; density 100, so 19.4 g. -->
<mujoco model="nut_assembly">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <include file="pegs_arena.xml"/>
  <worldbody>
    <body name="round_nut" pos="-0.11 -0.15 0.83">
      <joint name="round_nut_joint" type="free" damping="0.0005"/>
      <!-- each wall's local x is radial (its 0.0225 m thickness), local y along the ring -->
      <geom name="round_nut_wall_0" class="nut" pos="0.04245 0 0" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_1" class="nut" pos="0.03 0.03 0" euler="0 0 0.785398" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_2" class="nut" pos="0 0.04245 0" euler="0 0 1.570796" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_3" class="nut" pos="-0.03 0.03 0" euler="0 0 -0.785398" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_4" class="nut" pos="-0.04245 0 0" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_5" class="nut" pos="-0.03 -0.03 0" euler="0 0 0.785398" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_6" class="nut" pos="0 -0.04245 0" euler="0 0 1.570796" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_wall_7" class="nut" pos="0.03 -0.03 0" euler="0 0 -0.785398" size="0.01125 0.0225 0.01" rgba="0.6 0.62 0.66 1"/>
      <geom name="round_nut_handle" class="nut" pos="0.06 0 0" size="0.02525 0.015875 0.01" rgba="0.45 0.47 0.52 1"/>
      <site name="round_nut_handle_site" pos="0.06 0 0" size="0.003" group="2"/>
    </body>
  </worldbody>
</mujoco>
