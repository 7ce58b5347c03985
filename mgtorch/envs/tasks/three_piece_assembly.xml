<!-- ThreePieceAssembly (MimicGen): put piece 1 into the base's hole, then piece 2 over piece 1's ridge.
     Table and robot as robosuite's table arena: 0.8 x 0.8 m, top at z = 0.80, the Panda's base at (-0.56, 0, 0.912).

     Each piece is MimicGen's BoxPatternObject, a union of equal cubes (edge 2u) laid on a grid, written here as the
     fewest boxes that cover the same cells (the same shape and volume, so the same mass at the same density, with
     fewer coplanar contact pairs). Every body's frame is the centre of its bounding box, as robosuite's composite
     objects put it.
     - base (u 0.019, density 10000, 8.78 kg): a 0.19 x 0.19 x 0.038 m square frame, the 5 x 5 grid less its 3 x 3
       centre, so the hole is 0.114 m square.
     - piece_1 (u 0.017, density 100, 59 g): a 0.102 m square plate 0.034 m thick (6 mm of clearance per side in
       the hole) carrying a ridge 0.034 m wide (local x), 0.102 m long (local y) and 0.068 m high: an inverted T.
     - piece_2 (u 0.02, density 100, 141 g): two 0.04 x 0.12 x 0.08 m walls at local x = +/-0.04 leaving a slot
       0.04 m wide and 0.08 m high along local y (3 mm of clearance per side over the ridge), a 0.12 m square cap
       0.04 m thick over them and a 0.04 m cube knob on top.
     Contact as robosuite's composite objects: solref (0.02, 1), solimp (0.9, 0.95, 0.001), MuJoCo's default
     friction (1, 0.005, 0.0001) and condim 3; free joints with robosuite's damping 0.0005. -->
<mujoco model="three_piece_assembly">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <default>
    <default class="piece">
      <geom type="box" solref="0.02 1" solimp="0.9 0.95 0.001" friction="1 0.005 0.0001" density="100"
            contype="1" conaffinity="1"/>
    </default>
  </default>
  <asset>
    <material name="redwood" rgba="0.62 0.26 0.18 1" specular="0.4" shininess="0.1"/>
    <material name="redwood_light" rgba="0.78 0.42 0.28 1" specular="0.4" shininess="0.1"/>
    <material name="redwood_dark" rgba="0.48 0.2 0.14 1" specular="0.4" shininess="0.1"/>
  </asset>
  <worldbody>
    <geom name="table" type="box" pos="0 0 0.775" size="0.4 0.4 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <geom name="table_leg1" type="cylinder" pos="0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg2" type="cylinder" pos="-0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg3" type="cylinder" pos="0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg4" type="cylinder" pos="-0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <body name="base" pos="0 0 0.819">
      <joint name="base_joint" type="free" damping="0.0005"/>
      <geom name="base_wall_px" class="piece" pos="0.076 0 0" size="0.019 0.095 0.019" density="10000" material="redwood_dark"/>
      <geom name="base_wall_nx" class="piece" pos="-0.076 0 0" size="0.019 0.095 0.019" density="10000" material="redwood_dark"/>
      <geom name="base_wall_py" class="piece" pos="0 0.076 0" size="0.057 0.019 0.019" density="10000" material="redwood_dark"/>
      <geom name="base_wall_ny" class="piece" pos="0 -0.076 0" size="0.057 0.019 0.019" density="10000" material="redwood_dark"/>
    </body>
    <body name="piece_1" pos="0.15 0.17 0.851" quat="0.7071068 0 0 0.7071068">
      <joint name="piece_1_joint" type="free" damping="0.0005"/>
      <geom name="piece_1_plate" class="piece" pos="0 0 -0.034" size="0.051 0.051 0.017" material="redwood"/>
      <geom name="piece_1_ridge" class="piece" pos="0 0 0.017" size="0.017 0.051 0.034" material="redwood"/>
    </body>
    <body name="piece_2" pos="-0.17 -0.17 0.88" quat="0.7071068 0 0 0.7071068">
      <joint name="piece_2_joint" type="free" damping="0.0005"/>
      <geom name="piece_2_wall_px" class="piece" pos="0.04 0 -0.04" size="0.02 0.06 0.04" material="redwood_light"/>
      <geom name="piece_2_wall_nx" class="piece" pos="-0.04 0 -0.04" size="0.02 0.06 0.04" material="redwood_light"/>
      <geom name="piece_2_cap" class="piece" pos="0 0 0.02" size="0.06 0.06 0.02" material="redwood_light"/>
      <geom name="piece_2_knob" class="piece" pos="0 0 0.06" size="0.02 0.02 0.02" material="redwood_light"/>
    </body>
  </worldbody>
</mujoco>
