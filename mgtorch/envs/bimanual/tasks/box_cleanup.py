"""Two-arm box cleanup: each arm picks the cube on its own side and drops it into the box between them
(DexMimicGen's Box Cleanup setting, a parallel task: neither arm waits for the other).

Reset distribution: the box at (0.05, 0), shifted by up to +/-0.0 m (D0) or +/-0.03 m (D1) in x and y; cube0 about
(0, -0.25) and cube1 about (0, 0.25), each uniform within +/-0.03 m (D0) or +/-0.08 m (D1) in x and y, uniform yaw.
Subtasks, per arm: grasp its cube (signal `grasp0` / `grasp1`), then drop it into the box (object box). Success:
both cubes rest inside the box (centre within its inner walls, below its rim) and neither is held.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgtorch.envs.bimanual.task import ArmSubtask, BimanualTask
from mgtorch.envs.task import Placement
from mgtorch.envs.tasks.stack import place_free_body, pose_obs

TABLE_Z = 0.8
BOX_XY = np.array([0.05, 0.0])
BOX_INNER = np.array([0.09, 0.13])  # m, half-widths inside the walls
BOX_FLOOR_Z = 0.005
BOX_RIM = 0.065  # m, the walls' top above the box's origin
CUBE_HALF = 0.02
CUBE_XY = (np.array([0.0, -0.25]), np.array([0.0, 0.25]))
RANGES = {"D0": (0.0, 0.03), "D1": (0.03, 0.08)}  # variant -> (box shift half-range, cube half-range)


class TwoArmBoxCleanup(BimanualTask):
    name = "two_arm_box_cleanup"
    instruction = "Pick up the cube on each side, one arm each, and drop both cubes into the box between them."
    xml_file = Path(__file__).with_name("box_cleanup.xml")
    objects = ("cube0", "cube1", "box")
    variants = ("D0", "D1")
    arm_subtasks = tuple(
        (ArmSubtask(f"grasp{a}", object_ref=f"cube{a}", term_signal=f"grasp{a}", term_offset_range=(5, 10)),
         ArmSubtask(f"drop{a}", object_ref="box", term_signal=None, holds=f"cube{a}"))
        for a in range(2))  # type: ignore[assignment]
    symmetries = {"cube0": 4, "cube1": 4}  # noqa: RUF012
    horizon = 300
    table_z = TABLE_Z

    def placements(self, variant: str) -> dict[str, Placement]:
        b, r = RANGES[variant]
        out = {"box": Placement((BOX_XY[0] - b, BOX_XY[0] + b), (-b, b), (0.0, 0.0))}
        for a, xy in enumerate(CUBE_XY):
            out[f"cube{a}"] = Placement((xy[0] - r, xy[0] + r), (xy[1] - r, xy[1] + r))
        return out

    def sample_scene(self, env, rng: np.random.Generator, variant: str) -> None:
        b, r = RANGES[variant]
        place_free_body(env, "box", BOX_XY + rng.uniform(-b, b, 2), TABLE_Z + BOX_FLOOR_Z, 0.0)
        for a, xy in enumerate(CUBE_XY):
            place_free_body(env, f"cube{a}", xy + rng.uniform(-r, r, 2), TABLE_Z + CUBE_HALF,
                            rng.uniform(0, 2 * np.pi))

    def subtask_signals(self, env) -> dict[str, bool]:
        return {f"grasp{a}": env.is_grasping(f"cube{a}", a) for a in range(2)}

    def is_success(self, env) -> bool:
        box = env.object_pose("box")[:3, 3]
        for a in range(2):
            p = env.object_pose(f"cube{a}")[:3, 3]
            if not (np.all(np.abs(p[:2] - box[:2]) < BOX_INNER) and p[2] < box[2] + BOX_RIM):
                return False
        return not env.is_grasping("cube0") and not env.is_grasping("cube1")

    def object_obs(self, env) -> np.ndarray:
        parts = []
        for name in self.objects:
            p, q = pose_obs(env, name)
            parts += [p, q]
        rel = [env.data.site_xpos[arm.site_id] - env.object_pose(f"cube{a}")[:3, 3] for a, arm in enumerate(env.arms)]
        return np.concatenate(parts + rel)
