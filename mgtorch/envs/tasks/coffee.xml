<!-- Coffee (MimicGen's Coffee): put the pod into the machine's holder, close the hinged lid. Dimensions as MimicGen
     builds them (../shared TASKS.md section 8), table as robosuite's TableArena: 0.8 x 0.8 m, top at z = 0.80.

     coffee_machine (free joint, 6.32 kg, root 0.1105 m above its bottom; front = local +y): a body block
     0.173 x 0.201 x 0.221 m behind, a base plate in front with a decorative cup on it, and above the plate the pod
     holder: a cup of 64 boxes, inner radius 0.025 m (faces at 0.025 cos(pi/64)), outer 0.0295 m, 0.056 m deep,
     with a floor 2 mm above its bottom, carried by a bracket from the body. The lid (0.059 x 0.088 x 0.019 m)
     turns on a hinge about local x at its back edge, range 0 (closed) .. 120 degrees, damping 0.005; closed, its
     underside is 2.8 mm above the top of a seated pod. Open past vertical it rests on its stop; pushed forward past
     vertical it falls shut under its own weight.

     coffee_pod: robosuite's bounding box, 0.0486 m across and 0.0462 m tall, 6.6 g at density 100. MimicGen's pod
     is a mesh; here it is a convex frustum (24-gon, radius 0.0243 at the top, 0.01846 at the bottom: the bottom
     radius that gives the compiled 6.6 g), the tapered cup a coffee pod is. Seated, 0.7 mm of radial clearance
     remains at its rim and 6.5 mm at its bottom: let go 5 mm above the rim, the taper guides a pod up to about 8 mm
     off the holder's axis down onto the floor, and from 10 mm off it stays on the rim.

     Contact parameters are robosuite's: pod friction (1, 1, 1), solref (0.001, 1) (MuJoCo raises time constants
     under two steps to 2 dt = 0.004 s), solimp (0.998, 0.998, 0.001), condim 4; machine parts friction
     (0.95, 0.3, 0.1), condim 4; holder walls MuJoCo's default friction, solref (0.02, 1), solimp (0.9, 0.95, 0.001),
     its floor solimp (0.998, 0.998, 0.001). Geoms MimicGen builds from meshes (body block, lid) are boxes here;
     the decorative cup (no part of the task) is a solid cylinder. -->
<mujoco model="coffee">
  <compiler angle="radian" autolimits="true"/>
  <include file="../assets/scene_common.xml"/>
  <include file="../assets/panda.xml"/>
  <asset>
    <mesh name="pod_mesh" vertex="0.0243 0 0.0231  0.023472 0.006289 0.0231  0.021044 0.01215 0.0231
      0.017183 0.017183 0.0231  0.01215 0.021044 0.0231  0.006289 0.023472 0.0231  0 0.0243 0.0231
      -0.006289 0.023472 0.0231  -0.01215 0.021044 0.0231  -0.017183 0.017183 0.0231  -0.021044 0.01215 0.0231
      -0.023472 0.006289 0.0231  -0.0243 0 0.0231  -0.023472 -0.006289 0.0231  -0.021044 -0.01215 0.0231
      -0.017183 -0.017183 0.0231  -0.01215 -0.021044 0.0231  -0.006289 -0.023472 0.0231  0 -0.0243 0.0231
      0.006289 -0.023472 0.0231  0.01215 -0.021044 0.0231  0.017183 -0.017183 0.0231  0.021044 -0.01215 0.0231
      0.023472 -0.006289 0.0231
      0.018461 0 -0.0231  0.017832 0.004778 -0.0231  0.015988 0.009231 -0.0231  0.013054 0.013054 -0.0231
      0.009231 0.015988 -0.0231  0.004778 0.017832 -0.0231  0 0.018461 -0.0231  -0.004778 0.017832 -0.0231
      -0.009231 0.015988 -0.0231  -0.013054 0.013054 -0.0231  -0.015988 0.009231 -0.0231  -0.017832 0.004778 -0.0231
      -0.018461 0 -0.0231  -0.017832 -0.004778 -0.0231  -0.015988 -0.009231 -0.0231  -0.013054 -0.013054 -0.0231
      -0.009231 -0.015988 -0.0231  -0.004778 -0.017832 -0.0231  0 -0.018461 -0.0231  0.004778 -0.017832 -0.0231
      0.009231 -0.015988 -0.0231  0.013054 -0.013054 -0.0231  0.015988 -0.009231 -0.0231  0.017832 -0.004778 -0.0231"/>
  </asset>
  <default>
    <default class="machine">
      <geom type="box" density="1000" friction="0.95 0.3 0.1" condim="4" solref="0.001 1" solimp="0.998 0.998 0.001"
            rgba="0.13 0.13 0.13 1"/>
    </default>
    <!-- one of the holder's 64 wall boxes (MimicGen's hollow cylinder): radial half-thickness
         (0.0295 - 0.025) cos(pi/64) / 2, tangential half-width 0.0295 sin(pi/64), half-height 0.028 -->
    <default class="holder_wall">
      <geom type="box" size="0.0022473 0.0014475 0.028" density="1000" condim="4" solref="0.02 1"
            solimp="0.9 0.95 0.001" rgba="0.75 0.1 0.1 1"/>
    </default>
  </default>
  <worldbody>
    <geom name="table" type="box" pos="0 0 0.775" size="0.4 0.4 0.025" material="table" contype="1" conaffinity="1"
          friction="1 0.005 0.0001"/>
    <geom name="table_leg1" type="cylinder" pos="0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg2" type="cylinder" pos="-0.3 0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg3" type="cylinder" pos="0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>
    <geom name="table_leg4" type="cylinder" pos="-0.3 -0.3 0.375" size="0.025 0.375" material="table_legs" contype="0" conaffinity="0" group="1"/>

    <body name="coffee_machine" pos="0 -0.1 0.9105" quat="0.9659258 0 0 -0.2588190">
      <!-- robosuite's default free joint of an object (damping 0.0005): the machine can be pushed -->
      <joint name="coffee_machine_joint" type="free" damping="0.0005"/>
      <!-- density chosen so that the machine weighs robosuite's compiled 6.32 kg -->
      <geom name="coffee_machine_body" class="machine" pos="0 -0.05 0" size="0.0865 0.1005 0.1105" density="783"/>
      <geom name="coffee_machine_base_g0" class="machine" pos="0 0.1005 -0.1055" size="0.042 0.05 0.005"/>
      <geom name="coffee_machine_bracket" class="machine" pos="0 0.0635 0.0865" size="0.01 0.013 0.005"
            rgba="0.839 0.839 0.839 1"/>
      <geom name="coffee_machine_cup" class="machine" type="cylinder" pos="0 0.106 -0.0755" size="0.03 0.025"
            density="300" rgba="0.839 0.839 0.839 1"/>
      <body name="coffee_pod_holder" pos="0 0.1061 0.0635">
        <replicate count="64" euler="0 0 0.09817477">
          <geom name="holder_wall" class="holder_wall" pos="0.0272172 0 0"/>
        </replicate>
        <geom name="holder_floor" type="cylinder" pos="0 0 -0.021" size="0.0272172 0.005" density="1000" condim="4"
              solref="0.02 1" solimp="0.998 0.998 0.001" rgba="0.75 0.1 0.1 1"/>
      </body>
      <body name="coffee_machine_lid" pos="0 0.1045 0.106">
        <joint name="coffee_machine_lid_hinge" type="hinge" axis="1 0 0" pos="0 -0.044 0" range="0 2.0943951"
               damping="0.005"/>
        <geom name="coffee_machine_lid_g0" class="machine" size="0.0295 0.044 0.0095" rgba="0.25 0.25 0.27 1"/>
      </body>
    </body>

    <body name="coffee_pod" pos="-0.1 0.2 0.8231">
      <joint name="coffee_pod_joint" type="free" damping="0.0005"/>
      <geom name="coffee_pod_g0" type="mesh" mesh="pod_mesh" density="100" friction="1 1 1" condim="4"
            solref="0.001 1" solimp="0.998 0.998 0.001" rgba="0.839 0.839 0.839 1"/>
    </body>
  </worldbody>
</mujoco>
