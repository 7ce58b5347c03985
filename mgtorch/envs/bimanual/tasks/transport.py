"""Two-arm transport: robot0 lifts a bar out of its bin and hands it over to robot1 above the table's centre;
robot1 puts it into its own bin (DexMimicGen's Transport, a sequential task).

The object is a bar, not a cube: both grippers point down, and a handover needs room for two hands on the object
at once (robot0 holds it 4 cm from one end, robot1 takes it 4.5 cm from the other).

Reset distribution: bin0 at (0, -0.23) and bin1 at (0, 0.23), each shifted uniformly by up to +/-0.0 m (D0) or
+/-0.04 m (D1) in x and y; the bar in bin0, its centre within +/-0.01 m (D0) or +/-0.03 m (D1) of the bin's centre
and its yaw within +/-0.2 rad of the y axis. Subtasks: robot0 grasps the bar (signal `grasp0`), carries it to the
handover point (parallel; `at_handover`: the bar's centre within 3 cm of (0, 0, 1.0), held by robot0), releases it
once robot1 has it (sequential after robot1's `receive`; `released0`: robot0's fingers open and off the bar) and
retreats; robot1 receives the bar once robot0 has carried it there (sequential after `carry`; `grasp1`) and
places it (sequential after robot0's `release`: it may not pull the bar out of a closed hand). Success: the bar
rests inside bin1 (centre within the bin's inner walls, below 6 cm over the table), held by neither arm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgtorch.envs.bimanual.task import ArmSubtask, BimanualTask
from mgtorch.envs.task import Placement
from mgtorch.envs.tasks.stack import place_free_body, pose_obs

TABLE_Z = 0.8
BIN_Y = 0.23
BIN_INNER = 0.09  # m, half-width inside the walls
BIN_FLOOR_Z = 0.005  # the bin's origin above the table (its floor's half-thickness)
BAR_HALF = np.array([0.015, 0.07, 0.015])
HANDOVER = np.array([0.0, 0.0, 1.0])  # where robot0 brings the bar's centre
GRIP_OFFSET = (-0.04, 0.045)  # m along the bar's y axis: where robot0 and robot1 hold it
RANGES = {"D0": (0.0, 0.01), "D1": (0.04, 0.03)}  # variant -> (bin shift half-range, bar-in-bin half-range)
BAR_YAW = 0.2


class TwoArmTransport(BimanualTask):
    name = "two_arm_transport"
    instruction = ("Lift the bar out of the first bin, hand it over to the other arm above the middle of the "
                   "table and put it into the second bin.")
    xml_file = Path(__file__).with_name("transport.xml")
    objects = ("bar", "bin0", "bin1")
    variants = ("D0", "D1")
    arm_subtasks = (
        (ArmSubtask("grasp", object_ref="bar", term_signal="grasp0", term_offset_range=(5, 10)),
         ArmSubtask("carry", object_ref=None, term_signal="at_handover"),
         ArmSubtask("release", object_ref="bar", term_signal="released0", kind="sequential", after="receive"),
         ArmSubtask("retreat", object_ref=None, term_signal=None)),
        (ArmSubtask("receive", object_ref="bar", term_signal="grasp1", term_offset_range=(5, 10),
                    kind="sequential", after="carry"),
         ArmSubtask("place", object_ref="bin1", term_signal=None, kind="sequential", after="release")),
    )
    horizon = 500
    table_z = TABLE_Z

    def placements(self, variant: str) -> dict[str, Placement]:
        b, r = RANGES[variant]
        return {"bin0": Placement((-b, b), (-BIN_Y - b, -BIN_Y + b), (0.0, 0.0)),
                "bin1": Placement((-b, b), (BIN_Y - b, BIN_Y + b), (0.0, 0.0)),
                "bar": Placement((-b - r, b + r), (-BIN_Y - b - r, -BIN_Y + b + r), (-BAR_YAW, BAR_YAW))}

    def sample_scene(self, env, rng: np.random.Generator, variant: str) -> None:
        b, r = RANGES[variant]
        bins = [np.array([0.0, s * BIN_Y]) + rng.uniform(-b, b, 2) for s in (-1, 1)]
        for name, xy in zip(("bin0", "bin1"), bins, strict=True):
            place_free_body(env, name, xy, TABLE_Z + BIN_FLOOR_Z, 0.0)
        place_free_body(env, "bar", bins[0] + rng.uniform(-r, r, 2), TABLE_Z + 2 * BIN_FLOOR_Z + BAR_HALF[2],
                        rng.uniform(-BAR_YAW, BAR_YAW))

    def subtask_signals(self, env) -> dict[str, bool]:
        bar = env.object_pose("bar")[:3, 3]
        held0 = env.is_grasping("bar", 0)
        return {"grasp0": held0, "at_handover": held0 and bool(np.linalg.norm(bar - HANDOVER) < 0.03),
                "released0": not held0 and env.gripper_width(0) > 0.06, "grasp1": env.is_grasping("bar", 1)}

    def is_success(self, env) -> bool:
        bar, bin1 = env.object_pose("bar")[:3, 3], env.object_pose("bin1")[:3, 3]
        inside = bool(np.all(np.abs(bar[:2] - bin1[:2]) < BIN_INNER)) and bar[2] < TABLE_Z + 0.06
        return inside and not env.is_grasping("bar")

    def object_obs(self, env) -> np.ndarray:
        parts = []
        for name in self.objects:
            p, q = pose_obs(env, name)
            parts += [p, q]
        bar = env.object_pose("bar")[:3, 3]
        return np.concatenate(parts + [env.data.site_xpos[arm.site_id] - bar for arm in env.arms])
