"""Motion primitives for scripted demonstrators: straight-line moves and gripper actions as delta actions.

A primitive is a generator of 7-D delta actions; it reads the environment's measured state at every tick (the
demonstrator is closed-loop, like a teleoperator watching the robot), so the actions it yields are exactly those
a human would send through the same 20 Hz operational-space controller.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.envs.base import ManipulationEnv
from mgtorch.geometry_np import axis_angle_to_matrix, matrix_to_axis_angle

# gripper pointing straight down, fingers along world y: hand x = world x, hand z = -world z
R_DOWN = np.diag([1.0, -1.0, -1.0])


def nearest_symmetric_yaw(target: float, current: float, period: float) -> float:
    """The yaw equal to `target` modulo `period` that is closest to `current`."""
    return target + period * np.round((current - target) / period)


def move_to(env: ManipulationEnv, p: np.ndarray, R: np.ndarray, gripper: float, speed: float,
            rot_speed: float = 0.06, tol: float = 0.004, max_settle: int = 15) -> Iterator[np.ndarray]:
    """Straight line (position linear, rotation geodesic) from the measured pose to (p, R).

    speed: metres per control step of the commanded way-point; rot_speed: radians per step (0.06 rad at
    20 Hz, with the ease-in-out peak of pi/2 times the mean, keeps the wrist under Franka's 2.61 rad/s).
    After the line, keeps commanding (p, R) until the end-effector is within `tol` m (max `max_settle` steps).
    """
    T0 = env.eef_pose()
    p0, R0 = T0[:3, 3], T0[:3, :3]
    rv = matrix_to_axis_angle(R @ R0.T)
    n = int(np.ceil(max(np.linalg.norm(p - p0) / speed, np.linalg.norm(rv) / rot_speed, 1)))
    for k in range(1, n + 1):
        s = k / n
        s = 0.5 - 0.5 * np.cos(np.pi * s)  # ease in and out, as a human hand does
        yield action_towards(env, p0 + s * (p - p0), axis_angle_to_matrix(s * rv) @ R0, gripper)
    for _ in range(max_settle):
        if np.linalg.norm(env.eef_pose()[:3, 3] - p) < tol:
            break
        yield action_towards(env, p, R, gripper)


def servo_object(env: ManipulationEnv, body: str, goal: np.ndarray, R: np.ndarray, gripper: float, steps: int,
                 speed: float) -> Iterator[np.ndarray]:
    """Move a grasped object's measured position to `goal` (re-measured every tick), hand orientation R."""
    for _ in range(steps):
        eef, obj = env.eef_pose()[:3, 3], env.object_pose(body)[:3, 3]
        err = goal - obj
        norm = np.linalg.norm(err)
        if norm > speed:
            err *= speed / norm
        yield action_towards(env, eef + err, R, gripper)


def hold(env: ManipulationEnv, gripper: float, steps: int) -> Iterator[np.ndarray]:
    """Keep the current target pose (a pause, or waiting for the fingers) for `steps` control steps."""
    T = env.last_target.copy()
    for _ in range(steps):
        yield action_towards(env, T[:3, 3], T[:3, :3], gripper)


def action_towards(env: ManipulationEnv, p: np.ndarray, R: np.ndarray, gripper: float) -> np.ndarray:
    a = np.empty(7)
    a[:6] = env.controller.target_to_delta(env.data, p, R)
    a[6] = gripper
    return a


# --- pieces every task's demonstrator uses --------------------------------------------------------------------
OPEN, CLOSE = -1.0, 1.0


def wrap_angle(a: float) -> float:
    """`a` wrapped into [-pi, pi)."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def pause(env: ManipulationEnv, rng: np.random.Generator, gripper: float) -> Iterator[np.ndarray]:
    """A teleoperator's hesitation: 40% of the time, hold still for 1-5 control steps."""
    if rng.random() < 0.4:
        yield from hold(env, gripper, int(rng.integers(1, 6)))


def grasp_from_above(env: ManipulationEnv, rng: np.random.Generator, p_grasp: np.ndarray, R: np.ndarray,
                     speed: float) -> Iterator[np.ndarray]:
    """Approach from above, descend, close, wait for the fingers."""
    above = p_grasp + np.array([*rng.normal(0, 0.01, 2), rng.uniform(0.06, 0.12)])
    yield from move_to(env, above, R, OPEN, speed)
    yield from pause(env, rng, OPEN)
    yield from move_to(env, p_grasp, R, OPEN, speed * rng.uniform(0.4, 0.7), tol=0.003)
    yield from hold(env, CLOSE, int(rng.integers(6, 10)))
