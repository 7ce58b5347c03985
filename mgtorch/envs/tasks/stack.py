"""Stack: pick cube A (red, 4 cm) and place it on cube B (green, 5 cm).

Reset distribution (MimicGen, robosuite Stack): both cubes uniform in a square of half-width 0.08 m (D0) or
0.20 m (D1) around the table centre, uniform yaw, no overlap. Subtasks: grasp A (signal `grasp`, object A), then
place on B (object B). Success: A rests on B (in contact, centred above it) and the gripper has let go.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgtorch.envs.registry import register_task
from mgtorch.envs.task import SubtaskSpec, Task

TABLE_Z = 0.8
HALF_A, HALF_B = 0.02, 0.025
RANGES = {"D0": 0.08, "D1": 0.20}
IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])


def place_free_body(env, body: str, xy: np.ndarray, z: float, yaw: float) -> None:
    """Write a free joint's pose: position and a rotation about world z."""
    jid = env.model.body(body).jntadr[0]
    adr = env.model.jnt_qposadr[jid]
    env.data.qpos[adr:adr + 3] = (xy[0], xy[1], z)
    env.data.qpos[adr + 3:adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    env.data.qvel[env.model.jnt_dofadr[jid]:env.model.jnt_dofadr[jid] + 6] = 0.0


def pose_obs(env, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Position [3] and (x, y, z, w) quaternion [4] of a body; its sign starts on identity's side (``w >= 0``)
    and then stays continuous over the episode (`ManipulationEnv.observed_quat`)."""
    b = env.body_ids[name]
    w, x, y, z = env.observed_quat(name, env.data.xquat[b], IDENTITY_WXYZ)
    return env.data.xpos[b].copy(), np.array([x, y, z, w])


@register_task("stack")
class Stack(Task):
    xml_file = Path(__file__).with_name("stack.xml")
    objects = ("cubeA", "cubeB")
    variants = ("D0", "D1")
    subtasks = (
        SubtaskSpec("grasp", object_ref="cubeA", term_signal="grasp", term_offset_range=(10, 20)),
        SubtaskSpec("place", object_ref="cubeB", term_signal=None, holds="cubeA"),
    )
    perturb_object = "cubeA"
    symmetries = {"cubeA": 4, "cubeB": 4}  # noqa: RUF012
    horizon = 400

    def sample_scene(self, env, rng: np.random.Generator, variant: str) -> None:
        r = RANGES[variant]
        while True:  # rejection-sample non-overlapping footprints (robosuite's placement sampler)
            a, b = rng.uniform(-r, r, 2), rng.uniform(-r, r, 2)
            if np.linalg.norm(a - b) > (HALF_A + HALF_B) * np.sqrt(2) + 0.01:
                break
        place_free_body(env, "cubeA", a, TABLE_Z + HALF_A, rng.uniform(0, 2 * np.pi))
        place_free_body(env, "cubeB", b, TABLE_Z + HALF_B, rng.uniform(0, 2 * np.pi))

    def subtask_signals(self, env) -> dict[str, bool]:
        return {"grasp": env.is_grasping("cubeA")}

    def is_success(self, env) -> bool:
        pa, pb = env.data.xpos[env.body_ids["cubeA"]], env.data.xpos[env.body_ids["cubeB"]]
        above = abs(pa[2] - pb[2] - (HALF_A + HALF_B)) < 0.01 and np.linalg.norm(pa[:2] - pb[:2]) < HALF_B
        if not above:
            return False
        ga = tuple(np.flatnonzero(env.model.geom_bodyid == env.body_ids["cubeA"]))
        gb = tuple(np.flatnonzero(env.model.geom_bodyid == env.body_ids["cubeB"]))
        return env.contacts_between(ga, gb) and not env.contacts_between(env.pad_geoms, ga)

    def object_obs(self, env) -> np.ndarray:
        pa, qa = pose_obs(env, "cubeA")
        pb, qb = pose_obs(env, "cubeB")
        eef = env.data.site_xpos[env.site_id]
        return np.concatenate([pa, qa, pb, qb, eef - pa, eef - pb, pb - pa])
