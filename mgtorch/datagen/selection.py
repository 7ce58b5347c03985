"""Source segment selection strategies (MimicGen), listed in one registry at the end of this module.

Each strategy returns the index of the source demo to use for a subtask, given the candidates' segment start
poses and the current scene. `nearest_neighbor_robot_distance` measures how far the robot would have to travel,
so it compares the current pose with each segment's first pose *as the adapters map it into the current scene*
(T_obj_now @ T_obj_src^-1 @ T_src_start, against the same symmetric equivalent frame the adapters use), not with
the untransformed pose of the source scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mgtorch.geometry_np import make_pose, pose_inverse, rotation_about_z, rotation_angle
from mgtorch.registry import Registry


@dataclass
class SelectionContext:
    """What a strategy may look at. Poses are [4, 4] (world frame); `src_*` have one entry per candidate."""

    src_object_poses: np.ndarray | None  # [N, 4, 4] reference object at each source segment's start
    cur_object_pose: np.ndarray | None  # [4, 4] reference object now
    src_eef_poses: np.ndarray  # [N, 4, 4] first target pose of each source segment, in its source scene
    cur_eef_pose: np.ndarray  # [4, 4] where the transit to the chosen segment will start (the last target)
    nn_k: int = 3
    pos_weight: float = 1.0
    rot_weight: float = 1.0
    symmetry: int = 1  # the reference object's n-fold symmetry about its z axis (Task.symmetries)


Strategy = Callable[[SelectionContext, np.random.Generator], int]


def symmetry_turns(n: int) -> np.ndarray:
    """[n, 4, 4]: the turns by 2 pi k / n about z (k = 0..n-1), as poses in the object's own frame."""
    return make_pose(np.zeros(3), rotation_about_z(2 * np.pi * np.arange(n) / n))


def nearest_symmetric_frame(T_cur: np.ndarray, T_ref: np.ndarray, symmetry: int) -> np.ndarray:
    """The turn T_k [4, 4] (about the object's z, by 2 pi k / symmetry) for which T_cur @ T_k is closest in
    rotation to T_ref; the identity when symmetry is 1. Ties go to the smallest k."""
    if symmetry <= 1:
        return np.eye(4)
    turns = symmetry_turns(symmetry)
    return turns[int(np.argmin(rotation_angle(T_cur[:3, :3] @ turns[:, :3, :3], T_ref[:3, :3])))]


def transformed_start_poses(ctx: SelectionContext) -> np.ndarray:
    """[N, 4, 4]: each candidate's first segment pose mapped into the current scene, T_world_eef.

    T_new = (T_obj_now @ T_k) @ T_obj_src^-1 @ T_src_start, where T_k is the turn of the object's symmetric frames
    nearest that source's object frame (`nearest_symmetric_frame`, identity without symmetry): the generator hands
    the adapters exactly this frame, so this is the first pose the chosen segment will really start from. Without a
    reference object the segment is replayed untransformed, and so are its start poses.
    """
    if ctx.src_object_poses is None or ctx.cur_object_pose is None:
        return ctx.src_eef_poses
    T_now = np.stack([ctx.cur_object_pose @ nearest_symmetric_frame(ctx.cur_object_pose, T_src, ctx.symmetry)
                      for T_src in ctx.src_object_poses])  # [N, 4, 4]
    return T_now @ pose_inverse(ctx.src_object_poses) @ ctx.src_eef_poses


def pose_distance(src: np.ndarray, cur: np.ndarray, pos_weight: float, rot_weight: float,
                  symmetry: int = 1) -> np.ndarray:
    """w_p * |p_src - p_cur| + w_r * angle(R_src R_cur^T) for src [N, 4, 4], cur [4, 4] -> [N]; with
    `symmetry` n > 1 the angle is the smallest over cur's n equivalent frames."""
    dp = np.linalg.norm(src[:, :3, 3] - cur[:3, 3], axis=-1)
    R_cur = cur[:3, :3] @ symmetry_turns(max(symmetry, 1))[:, :3, :3]  # [n, 3, 3]
    angle = rotation_angle(src[:, None, :3, :3], R_cur[None]).min(axis=1)
    return pos_weight * dp + rot_weight * angle


def _choose_among_nearest(dist: np.ndarray, k: int, rng: np.random.Generator) -> int:
    k = min(k, len(dist))
    nearest = np.argsort(dist, kind="stable")[:k]
    return int(nearest[rng.integers(k)])


def select_random(ctx: SelectionContext, rng: np.random.Generator) -> int:
    return int(rng.integers(len(ctx.src_eef_poses)))


def select_nearest_object(ctx: SelectionContext, rng: np.random.Generator) -> int:
    """Uniform among the nn_k sources whose reference object pose is closest to the current one."""
    if ctx.src_object_poses is None or ctx.cur_object_pose is None:
        return select_random(ctx, rng)
    d = pose_distance(ctx.src_object_poses, ctx.cur_object_pose, ctx.pos_weight, ctx.rot_weight, ctx.symmetry)
    return _choose_among_nearest(d, ctx.nn_k, rng)


def select_nearest_robot(ctx: SelectionContext, rng: np.random.Generator) -> int:
    """Uniform among the nn_k sources whose transformed segment start is closest to where the end-effector's
    transit starts (the distance it would travel; the end-effector has no symmetry, so plain frames)."""
    d = pose_distance(transformed_start_poses(ctx), ctx.cur_eef_pose, ctx.pos_weight, ctx.rot_weight)
    return _choose_among_nearest(d, ctx.nn_k, rng)


SELECTION: Registry[Strategy] = Registry("selection strategy", {
    "random": select_random,
    "nearest_neighbor_object": select_nearest_object,
    "nearest_neighbor_robot_distance": select_nearest_robot,
})
register_selection = SELECTION.register
get_selection = SELECTION.lookup
