<!-- robosuite's pegs arena with its square nut: the scene Square and NutAssembly share (included by square.xml and
     nut_assembly.xml). Dimensions as robosuite builds them: table 0.8 x 0.8 m with its top at z = 0.82; the square
     peg a 0.032 m square box 0.20 m long centred at z 0.85 (it stands 0.13 m above the table) at (0.23, 0.10); the
     round peg (r 0.02 m) at (0.23, -0.10); the square nut a 0.02 m thick square ring, 0.0875 m outer and 0.0455 m
     hole, with a 0.0505 x 0.03175 m handle. Both pegs are mocap bodies so their poses are part of the simulator
     state (MimicGen's Square D1/D2 move them at reset). -->
<mujocoinclude>
  <default>
    <!-- robosuite's nuts: density 100, friction (0.95, 0.3, 0.1), solref (0.02, 1), solimp (0.998, 0.998, 0.001),
         condim 4 -->
    <default class="nut">
      <geom type="box" density="100" rgba="0.75 0.55 0.2 1" friction="0.95 0.3 0.1" condim="4" solref="0.02 1"
            solimp="0.998 0.998 0.001"/>
      <!-- density 110, so that these boxes (robosuite's overlap at the corners) weigh robosuite's compiled 15.8 g -->
      <default class="square_nut">
        <geom density="110"/>
      </default>
    </default>
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0 0 0.795" size="0.4 0.4 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <geom name="table_leg1" type="cylinder" pos="0.3 0.3 0.3875" size="0.025 0.3875" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg2" type="cylinder" pos="-0.3 0.3 0.3875" size="0.025 0.3875" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg3" type="cylinder" pos="0.3 -0.3 0.3875" size="0.025 0.3875" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg4" type="cylinder" pos="-0.3 -0.3 0.3875" size="0.025 0.3875" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <body name="nut" pos="-0.11 0.15 0.83">
      <joint name="nut_joint" type="free" damping="0.0005"/>
      <geom name="nut_wall_px" class="square_nut" pos="0.03325 0 0" size="0.0105 0.04375 0.01"/>
      <geom name="nut_wall_nx" class="square_nut" pos="-0.03325 0 0" size="0.0105 0.04375 0.01"/>
      <geom name="nut_wall_py" class="square_nut" pos="0 0.03325 0" size="0.02275 0.0105 0.01"/>
      <geom name="nut_wall_ny" class="square_nut" pos="0 -0.03325 0" size="0.02275 0.0105 0.01"/>
      <geom name="nut_handle" class="square_nut" pos="0.054 0 0" size="0.02525 0.015875 0.01" rgba="0.6 0.4 0.15 1"/>
      <site name="nut_handle_site" pos="0.054 0 0" size="0.003" group="2"/>
    </body>
    <body name="peg" mocap="true" pos="0.23 0.1 0.85">
      <geom name="peg_g" type="box" size="0.016 0.016 0.1" rgba="0.5 0.5 0.55 1" friction="1 0.005 0.0001"
            contype="1" conaffinity="1"/>
    </body>
    <body name="round_peg" mocap="true" pos="0.23 -0.1 0.85">
      <geom name="round_peg_g" type="cylinder" size="0.02 0.1" rgba="0.45 0.45 0.5 1" friction="1 0.005 0.0001"
            contype="1" conaffinity="1"/>
    </body>
  </worldbody>
</mujocoinclude>
