"""Square: grasp a square nut by its handle and place it over a square peg (robosuite NutAssemblySquare).

Reset distributions (MimicGen): D0 nut x in (-0.115, -0.11), y in (0.11, 0.225), uniform yaw, peg fixed at
(0.23, 0.10); D1 nut as D0's area widened and the peg anywhere in x (-0.1, 0.3), y (-0.2, 0.2); D2 nut and peg in
+/-0.25 m with the peg rotated by [0, pi/2]. Subtasks: grasp the nut (signal `grasp`, object nut), then insert
(object peg). Success: the nut is down on the peg and released: its centre within 1.2 cm of the peg axis, less
than 4 cm above the table (the peg is 10 cm tall; robosuite's check is 5 cm) and no finger touches it. The ring
can only get there by sliding over the peg (6 mm clearance per side), so success requires solving the contact
problem of the insertion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgtorch.envs.registry import register_task
from mgtorch.envs.task import SubtaskSpec, Task
from mgtorch.envs.tasks.stack import TABLE_Z, place_free_body, pose_obs

NUT_HALF_HEIGHT = 0.008
PEG_HALF_HEIGHT = 0.05
PEG_D0 = np.array([0.23, 0.10])


@register_task("square")
class Square(Task):
    xml_file = Path(__file__).with_name("square.xml")
    objects = ("nut", "peg")
    variants = ("D0", "D1", "D2")
    subtasks = (
        SubtaskSpec("grasp", object_ref="nut", term_signal="grasp", term_offset_range=(10, 20)),
        SubtaskSpec("insert", object_ref="peg", term_signal=None, holds="nut"),
    )
    perturb_object = "nut"
    symmetries = {"peg": 4}  # noqa: RUF012  (a square peg takes the nut in four orientations; the nut has a handle)
    horizon = 500

    def sample_scene(self, env, rng: np.random.Generator, variant: str) -> None:
        peg_yaw = 0.0
        if variant == "D0":
            nut = np.array([rng.uniform(-0.115, -0.11), rng.uniform(0.11, 0.225)])
            peg = PEG_D0.copy()
        else:
            while True:
                if variant == "D1":
                    nut = np.array([rng.uniform(-0.2, 0.0), rng.uniform(-0.225, 0.225)])
                    peg = np.array([rng.uniform(-0.1, 0.3), rng.uniform(-0.2, 0.2)])
                else:
                    nut, peg = rng.uniform(-0.25, 0.25, 2), rng.uniform(-0.25, 0.25, 2)
                    peg_yaw = rng.uniform(0, np.pi / 2)
                if np.linalg.norm(nut - peg) > 0.15:  # nut with handle must not overlap the peg
                    break
        place_free_body(env, "nut", nut, TABLE_Z + NUT_HALF_HEIGHT, rng.uniform(0, 2 * np.pi))
        mid = env.model.body("peg").mocapid[0]
        env.data.mocap_pos[mid] = (peg[0], peg[1], TABLE_Z + PEG_HALF_HEIGHT)
        env.data.mocap_quat[mid] = (np.cos(peg_yaw / 2), 0.0, 0.0, np.sin(peg_yaw / 2))

    def subtask_signals(self, env) -> dict[str, bool]:
        return {"grasp": env.is_grasping("nut")}

    def is_success(self, env) -> bool:
        pn = env.data.xpos[env.body_ids["nut"]]
        pp = env.data.xpos[env.body_ids["peg"]]
        if not (np.linalg.norm(pn[:2] - pp[:2]) < 0.012 and pn[2] < TABLE_Z + 0.04):
            return False
        nut_geoms = tuple(np.flatnonzero(env.model.geom_bodyid == env.body_ids["nut"]))
        return not env.contacts_between(env.pad_geoms, nut_geoms)

    def object_obs(self, env) -> np.ndarray:
        pn, qn = pose_obs(env, "nut")
        pp, qp = pose_obs(env, "peg")
        eef = env.data.site_xpos[env.site_id]
        return np.concatenate([pn, qn, eef - pn, pp, qp, eef - pp])
