"""Source segment selection strategies (MimicGen), one registry.

Each strategy returns the index of the source demo to use for a subtask, given the candidates' segment start
poses and the current scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mgtorch.errors import UnknownNameError


@dataclass
class SelectionContext:
    """What a strategy may look at. Poses are [4, 4] (world frame); `src_*` have one entry per candidate."""

    src_object_poses: np.ndarray | None  # [N, 4, 4] reference object at each source segment's start
    cur_object_pose: np.ndarray | None  # [4, 4] reference object now
    src_eef_poses: np.ndarray  # [N, 4, 4] first target pose of each source segment
    cur_eef_pose: np.ndarray  # [4, 4]
    nn_k: int = 3
    pos_weight: float = 1.0
    rot_weight: float = 1.0


Strategy = Callable[[SelectionContext, np.random.Generator], int]
SELECTION: dict[str, Strategy] = {}


def register_selection(name: str) -> Callable[[Strategy], Strategy]:
    def deco(fn: Strategy) -> Strategy:
        SELECTION[name] = fn
        return fn

    return deco


def get_selection(name: str) -> Strategy:
    if name not in SELECTION:
        raise UnknownNameError(f"unknown selection strategy {name!r}; choose one of {sorted(SELECTION)}")
    return SELECTION[name]


def pose_distance(src: np.ndarray, cur: np.ndarray, pos_weight: float, rot_weight: float) -> np.ndarray:
    """w_p * |p_src - p_cur| + w_r * angle(R_src R_cur^T) for src [N, 4, 4], cur [4, 4] -> [N]."""
    dp = np.linalg.norm(src[:, :3, 3] - cur[:3, 3], axis=-1)
    R = src[:, :3, :3] @ cur[:3, :3].T
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return pos_weight * dp + rot_weight * np.arccos(cos)


def _choose_among_nearest(dist: np.ndarray, k: int, rng: np.random.Generator) -> int:
    k = min(k, len(dist))
    nearest = np.argsort(dist, kind="stable")[:k]
    return int(nearest[rng.integers(k)])


@register_selection("random")
def select_random(ctx: SelectionContext, rng: np.random.Generator) -> int:
    return int(rng.integers(len(ctx.src_eef_poses)))


@register_selection("nearest_neighbor_object")
def select_nearest_object(ctx: SelectionContext, rng: np.random.Generator) -> int:
    """Uniform among the nn_k sources whose reference object pose is closest to the current one."""
    if ctx.src_object_poses is None or ctx.cur_object_pose is None:
        return select_random(ctx, rng)
    d = pose_distance(ctx.src_object_poses, ctx.cur_object_pose, ctx.pos_weight, ctx.rot_weight)
    return _choose_among_nearest(d, ctx.nn_k, rng)


@register_selection("nearest_neighbor_robot_distance")
def select_nearest_robot(ctx: SelectionContext, rng: np.random.Generator) -> int:
    """Uniform among the nn_k sources whose segment starts closest to where the end-effector is now."""
    d = pose_distance(ctx.src_eef_poses, ctx.cur_eef_pose, ctx.pos_weight, ctx.rot_weight)
    return _choose_among_nearest(d, ctx.nn_k, rng)
