<!-- Square (robosuite's NutAssemblySquare, MimicGen's Square): a square nut with a handle, to be placed over the
     square peg. The scene is robosuite's pegs arena with the square nut (pegs_arena.xml, shared with NutAssembly);
     the round peg is a fixture in D0 (MimicGen's D1/D2 move it out of the scene). -->
<mujoco model="square">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <include file="pegs_arena.xml"/>
</mujoco>
