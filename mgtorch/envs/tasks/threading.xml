<!-- Threading (MimicGen's Threading): push the needle's shaft through the small square ring on top of the tripod.
     Dimensions as MimicGen's NeedleObject and RingTripodObject compile (../shared TASKS.md section 7): table
     0.8 x 0.8 m with its top at z = 0.80, centred at the origin; the Panda's base at (-0.56, 0, 0.912).
     needle: a 0.01 x 0.12 x 0.01 m shaft whose tip points along the body's -y (tip at y = -0.08), on a 0.04 m handle
       cube centred at y = +0.06; the body origin is the centre of its 0.04 x 0.16 x 0.04 box; 7.6 g.
     tripod: three tilted capsule legs, a 0.10 m square base plate and a 0.086 m post carrying a ring of 20 small
       boxes in the body's y-z plane, centred 0.088 m above the body origin: 0.024 m outer, a 0.016 m square hole
       (3 mm of clearance per side around the shaft), 0.01 m thick along the hole's axis, the body's x; 18.1 g.
     Both are free bodies, density 100, robosuite's free-joint damping (0.0005) and contact softness
     (solref 0.02 1, solimp 0.9 0.95 0.001); shaft and ring have MimicGen's low friction (0.3) for the insertion.
     Nothing is welded or excluded: the shaft goes through the hole only by contact with the ring's boxes. -->
<mujoco model="threading">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <default>
    <default class="needle">
      <geom type="box" density="100" rgba="0.36 0.22 0.12 1" friction="1 0.005 0.0001" solref="0.02 1"
            solimp="0.9 0.95 0.001"/>
    </default>
    <default class="tripod">
      <geom type="box" density="100" rgba="0.82 0.68 0.48 1" friction="1 0.005 0.0001" solref="0.02 1"
            solimp="0.9 0.95 0.001"/>
      <default class="ring">
        <geom size="0.005 0.002 0.002" friction="0.3 0.005 0.0001" rgba="0.72 0.55 0.32 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0 0 0.775" size="0.4 0.4 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <geom name="table_leg1" type="cylinder" pos="0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg2" type="cylinder" pos="-0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg3" type="cylinder" pos="0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg4" type="cylinder" pos="-0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <body name="needle" pos="-0.12 0.2 0.82">
      <joint name="needle_joint" type="free" damping="0.0005"/>
      <geom name="needle_shaft" class="needle" pos="0 -0.02 0" size="0.005 0.06 0.005" friction="0.3 0.005 0.0001"/>
      <geom name="needle_handle" class="needle" pos="0 0.06 0" size="0.02 0.02 0.02"/>
      <site name="needle_tip" pos="0 -0.08 0" size="0.002" group="2"/>
    </body>
    <body name="tripod" pos="0 -0.15 0.897" quat="0.7071068 0 0 0.7071068">
      <joint name="tripod_joint" type="free" damping="0.0005"/>
      <!-- legs: capsules r 0.01, half-length 0.03, centred at z -0.06 and tilted 30 degrees towards the centre -->
      <geom name="tripod_leg_0" class="tripod" type="capsule" size="0.01"
            fromto="-0.050607 -0.050607 -0.085981 -0.029393 -0.029393 -0.034019"/>
      <geom name="tripod_leg_1" class="tripod" type="capsule" size="0.01"
            fromto="-0.050607 0.050607 -0.085981 -0.029393 0.029393 -0.034019"/>
      <geom name="tripod_leg_2" class="tripod" type="capsule" size="0.01"
            fromto="0.055 0 -0.085981 0.025 0 -0.034019"/>
      <geom name="tripod_base" class="tripod" pos="0 0 -0.015" size="0.05 0.05 0.005"/>
      <geom name="tripod_post" class="tripod" pos="0 0 0.033" size="0.005 0.005 0.043"/>
      <!-- the ring: a 6 x 6 grid of 4 mm cells in the y-z plane (z 0.078 .. 0.098) without its 4 x 4 centre -->
      <geom name="tripod_ring_0" class="ring" pos="0 -0.010 0.078"/>
      <geom name="tripod_ring_1" class="ring" pos="0 -0.006 0.078"/>
      <geom name="tripod_ring_2" class="ring" pos="0 -0.002 0.078"/>
      <geom name="tripod_ring_3" class="ring" pos="0 0.002 0.078"/>
      <geom name="tripod_ring_4" class="ring" pos="0 0.006 0.078"/>
      <geom name="tripod_ring_5" class="ring" pos="0 0.010 0.078"/>
      <geom name="tripod_ring_6" class="ring" pos="0 -0.010 0.082"/>
      <geom name="tripod_ring_7" class="ring" pos="0 0.010 0.082"/>
      <geom name="tripod_ring_8" class="ring" pos="0 -0.010 0.086"/>
      <geom name="tripod_ring_9" class="ring" pos="0 0.010 0.086"/>
      <geom name="tripod_ring_10" class="ring" pos="0 -0.010 0.090"/>
      <geom name="tripod_ring_11" class="ring" pos="0 0.010 0.090"/>
      <geom name="tripod_ring_12" class="ring" pos="0 -0.010 0.094"/>
      <geom name="tripod_ring_13" class="ring" pos="0 0.010 0.094"/>
      <geom name="tripod_ring_14" class="ring" pos="0 -0.010 0.098"/>
      <geom name="tripod_ring_15" class="ring" pos="0 -0.006 0.098"/>
      <geom name="tripod_ring_16" class="ring" pos="0 -0.002 0.098"/>
      <geom name="tripod_ring_17" class="ring" pos="0 0.002 0.098"/>
      <geom name="tripod_ring_18" class="ring" pos="0 0.006 0.098"/>
      <geom name="tripod_ring_19" class="ring" pos="0 0.010 0.098"/>
      <site name="tripod_ring_centre" pos="0 0 0.088" size="0.002" group="2"/>
    </body>
  </worldbody>
</mujoco>
