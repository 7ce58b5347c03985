"""Two-arm lift tray: both arms grasp the tray's handles and lift it level (DexMimicGen's Tray Lift, a
coordination task).

Reset distribution: the tray's centre uniform in x, y within +/-0.03 m (D0) or +/-0.08 m (D1) of the table centre,
yaw uniform in +/-0.15 rad (D0) or +/-0.5 rad (D1), resting on the table. Subtasks: each arm grasps its handle
(parallel: its own source and transform; signals `grasp0`, `grasp1`), then both lift (coordination: the same
source demo and tray transform, started together and executed step for step). Success: the tray is more than
0.10 m above the table (robosuite's TwoArmLift) and level within 10 degrees (robosuite allows 30; the tray is to
be lifted level).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgtorch.envs.bimanual.task import ArmSubtask, BimanualTask
from mgtorch.envs.task import Placement
from mgtorch.envs.tasks.stack import place_free_body, pose_obs

TABLE_Z = 0.8
PLATE_HALF_Z = 0.006
HANDLE_Y = 0.16  # m, each handle's offset from the tray's centre along the tray's y axis
HANDLE_Z = 0.026  # m, the handles' centre above the tray's origin
RANGES = {"D0": (0.03, 0.15), "D1": (0.08, 0.5)}  # variant -> (half-width of x and y, half-range of yaw)
LIFT_HEIGHT = 0.10
MAX_TILT = np.deg2rad(10.0)


class TwoArmLiftTray(BimanualTask):
    name = "two_arm_lift_tray"
    instruction = "Grasp the tray by its two handles, one arm on each, and lift it level."
    xml_file = Path(__file__).with_name("lift_tray.xml")
    objects = ("tray",)
    variants = ("D0", "D1")
    arm_subtasks = (
        (ArmSubtask("grasp_handle0", object_ref="tray", term_signal="grasp0", term_offset_range=(5, 10)),
         ArmSubtask("lift", object_ref="tray", term_signal=None, kind="coordination")),
        (ArmSubtask("grasp_handle1", object_ref="tray", term_signal="grasp1", term_offset_range=(5, 10)),
         ArmSubtask("lift", object_ref="tray", term_signal=None, kind="coordination")),
    )
    horizon = 300
    table_z = TABLE_Z

    def placements(self, variant: str) -> dict[str, Placement]:
        r, yaw = RANGES[variant]
        return {"tray": Placement((-r, r), (-r, r), (-yaw, yaw))}

    def sample_scene(self, env, rng: np.random.Generator, variant: str) -> None:
        r, yaw = RANGES[variant]
        place_free_body(env, "tray", rng.uniform(-r, r, 2), TABLE_Z + PLATE_HALF_Z, rng.uniform(-yaw, yaw))

    def subtask_signals(self, env) -> dict[str, bool]:
        return {"grasp0": env.is_grasping("tray", 0), "grasp1": env.is_grasping("tray", 1)}

    def is_success(self, env) -> bool:
        T = env.object_pose("tray")
        return bool(T[2, 3] > TABLE_Z + PLATE_HALF_Z + LIFT_HEIGHT and T[2, 2] > np.cos(MAX_TILT))

    def object_obs(self, env) -> np.ndarray:
        p, q = pose_obs(env, "tray")
        rel = [env.data.site_xpos[arm.site_id] - p for arm in env.arms]
        return np.concatenate([p, q, *rel])
