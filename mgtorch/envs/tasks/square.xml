<!-- Square: a square nut with a handle, to be placed over a square peg (robosuite's NutAssemblySquare).
     The nut is a ring of four boxes around a 4.2 cm hole; the peg is 3 cm square, 10 cm tall. The peg is a mocap
     body so that its pose is part of the simulator state (D1/D2 move it at reset). -->
<mujoco model="square">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <default>
    <default class="nut">
      <geom type="box" density="600" rgba="0.75 0.55 0.2 1" friction="1 0.005 0.0001" condim="4"/>
    </default>
  </default>
  <worldbody>
    <body name="nut" pos="-0.11 0.15 0.808">
      <freejoint name="nut_joint"/>
      <geom name="nut_wall_px" class="nut" pos="0.026 0 0" size="0.005 0.031 0.008"/>
      <geom name="nut_wall_nx" class="nut" pos="-0.026 0 0" size="0.005 0.031 0.008"/>
      <geom name="nut_wall_py" class="nut" pos="0 0.026 0" size="0.021 0.005 0.008"/>
      <geom name="nut_wall_ny" class="nut" pos="0 -0.026 0" size="0.021 0.005 0.008"/>
      <geom name="nut_handle" class="nut" pos="0.061 0 0" size="0.03 0.008 0.008" rgba="0.6 0.4 0.15 1"/>
      <site name="nut_handle_site" pos="0.065 0 0" size="0.003" group="2"/>
    </body>
    <body name="peg" mocap="true" pos="0.23 0.1 0.85">
      <geom name="peg_g" type="box" size="0.015 0.015 0.05" rgba="0.5 0.5 0.55 1" friction="1 0.005 0.0001"
            contype="1" conaffinity="1"/>
    </body>
  </worldbody>
</mujoco>
