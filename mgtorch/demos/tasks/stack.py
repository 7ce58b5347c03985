"""The Stack demonstrator: grasp cube A with the fingers clear of B, lift, line A up over B, let go."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.demos.motion import (
    CLOSE,
    OPEN,
    R_DOWN,
    grasp_from_above,
    hold,
    move_to,
    nearest_symmetric_yaw,
    pause,
)
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.stack import HALF_A, HALF_B
from mgtorch.geometry_np import heading, rotation_about_z


def _clear_grasp_yaw(obj_yaw: float, hand_yaw: float, to_obstacle: np.ndarray) -> float:
    """Of the two grasps of a cube (fingers across either pair of faces), the one whose fingers stay clear of a
    nearby obstacle, preferring less wrist rotation when both are clear."""
    best, best_score = 0.0, np.inf
    direction = to_obstacle / (np.linalg.norm(to_obstacle) + 1e-9)
    for k in range(2):
        yaw = nearest_symmetric_yaw(obj_yaw + k * np.pi / 2, hand_yaw, np.pi)
        fingers = np.array([-np.sin(yaw), np.cos(yaw)])  # hand y axis in the world
        score = abs(fingers @ direction) + 0.1 * abs(yaw - hand_yaw)
        if score < best_score:
            best, best_score = yaw, score
    return best


def stack_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    speed = rng.uniform(0.012, 0.022)
    TA = env.object_pose("cubeA")
    yaw = _clear_grasp_yaw(heading(TA[:3, :3]), heading(env.eef_pose()[:3, :3]),
                           env.object_pose("cubeB")[:2, 3] - TA[:2, 3])
    R = rotation_about_z(yaw) @ R_DOWN
    p_grasp = TA[:3, 3] + np.array([0.0, 0.0, rng.uniform(-0.004, 0.004)])
    yield from grasp_from_above(env, rng, p_grasp, R, speed)
    lift = rng.uniform(0.08, 0.14)
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0, 0, lift]), R, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    # transport: align cube A's centre over cube B (closed loop on the measured cube pose)
    TB = env.object_pose("cubeB")
    yaw_b = nearest_symmetric_yaw(heading(TB[:3, :3]), yaw, np.pi / 2)
    R_place = rotation_about_z(yaw_b) @ R_DOWN
    for height, sp in ((rng.uniform(0.03, 0.06), speed), (0.004, speed * 0.5)):
        eef, pa = env.eef_pose()[:3, 3], env.object_pose("cubeA")[:3, 3]
        goal_a = TB[:3, 3] + np.array([0, 0, HALF_A + HALF_B + height])
        yield from move_to(env, eef + goal_a - pa, R_place, CLOSE, sp, tol=0.003)
    yield from hold(env, OPEN, int(rng.integers(5, 9)))
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0, 0, rng.uniform(0.04, 0.08)]), R_place, OPEN, speed)
