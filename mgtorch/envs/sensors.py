"""Sensors that let a control step's physics run in C while every physics step is still measured.

`mujoco.rollout` steps MuJoCo n times in one call and returns the state and the sensor readings after each step,
so whatever a per-step measurement needs must be a sensor. `add_validity_sensors` adds, to a model being built:

- `validity_tau_<joint>`: `jointactuatorfrc`, the total actuator torque on each arm joint (qfrc_actuator, after
  MuJoCo's `actuatorfrcrange` clamp);
- `validity_contact_any`: `contact` over every contact, reduced to the deepest one: how many contacts the step
  has and the smallest distance (negative: penetration);
- `validity_contact_table`: the same for contacts between the robot (the subtree of its base body) and the table.

Sensors only read the simulation: the dynamics, and so every stored state, are the same with or without them.
Their readings after `mj_step` describe the state the step started from, as `data.contact` does.
"""

from __future__ import annotations

import mujoco

TAU_PREFIX = "validity_tau_"
CONTACT_ANY = "validity_contact_any"
CONTACT_TABLE = "validity_contact_table"
# the `contact` sensor's data fields (bits of its first integer parameter) and reductions, as MJCF spells them
_FOUND, _DIST = 1, 8
_MINDIST = 1


def add_validity_sensors(spec: mujoco.MjSpec, arm_joints: tuple[str, ...], robot_root: str, table_geom: str
                         ) -> None:
    """Add the sensors above to `spec` (before compiling): torques of `arm_joints`, contacts of the body
    `robot_root`'s subtree with the geom `table_geom`."""
    for joint in arm_joints:
        spec.add_sensor(name=TAU_PREFIX + joint, type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=joint)
    contact = {"type": mujoco.mjtSensor.mjSENS_CONTACT, "intprm": [_FOUND | _DIST, _MINDIST, 1]}
    spec.add_sensor(name=CONTACT_ANY, **contact)
    spec.add_sensor(name=CONTACT_TABLE, objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=robot_root,
                    reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=table_geom, **contact)


def compile_with_sensors(xml_file: str, arm_joints: tuple[str, ...], robot_root: str, table_geom: str
                         ) -> mujoco.MjModel:
    """The model of the MJCF file `xml_file` with the validity sensors added (see `add_validity_sensors`)."""
    spec = mujoco.MjSpec.from_file(xml_file)
    add_validity_sensors(spec, arm_joints, robot_root, table_geom)
    return spec.compile()


def sensor_columns(model: mujoco.MjModel, arm_joints: tuple[str, ...]) -> dict[str, list[int]] | None:
    """Columns of `sensordata` for the torques (one per joint) and the two contact sensors (found, dist); None if
    the model was built without them."""
    try:
        tau = [int(model.sensor_adr[model.sensor(TAU_PREFIX + j).id]) for j in arm_joints]
        any_, table = (int(model.sensor_adr[model.sensor(name).id]) for name in (CONTACT_ANY, CONTACT_TABLE))
    except KeyError:
        return None
    return {"tau": tau, "any": [any_, any_ + 1], "table": [table, table + 1]}
