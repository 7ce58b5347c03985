"""The Threading demonstrator: grasp the needle's handle from above, lift it to the ring's height while turning it
to point along the hole's axis, line the tip up a few centimetres before the hole, push the shaft through while
watching the measured needle, let go."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.demos.motion import CLOSE, OPEN, R_DOWN, action_towards, hold, move_to, pause, wrap_angle
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.threading import HANDLE_CENTRE, RING_CENTRE, SHAFT_CENTRE, TIP
from mgtorch.geometry_np import (
    axis_angle_to_matrix,
    heading,
    matrix_to_axis_angle,
    rotation_about_z,
    transform_points,
)

WRIST_MARGIN = 0.35  # rad kept between the planned joint-7 angle and its stops (the estimate below is rough)
ALIGNED = 0.0012  # m: lateral error of tip and shaft centre off the hole's axis below which the push goes on
MAX_ALIGN_STEPS = 40  # control steps the line-up may take before the push starts anyway


def insertion_direction(T_needle: np.ndarray, T_tripod: np.ndarray) -> np.ndarray:
    """Unit horizontal direction [3] (world) the shaft moves along through the hole: the hole's axis (the
    tripod's x), pointing from the needle's side of the ring to the other."""
    axis = T_tripod[:3, 0].copy()
    axis[2] = 0.0
    axis /= np.linalg.norm(axis)
    ring = transform_points(T_tripod, RING_CENTRE)
    return -axis if (T_needle[:3, 3] - ring) @ axis > 0 else axis


def _wrist_plan(env: ManipulationEnv, needle_yaw: float, turn: float) -> float:
    """The hand's grasp yaw (fingers across the handle, one of two yaws half a turn apart) that keeps joint 7
    off its stops at the grasp and after turning the needle by `turn`; with the gripper pointing down joint 7
    turns against the hand's yaw (q7 ~ q7_now - (yaw - yaw_now)). Of the feasible two, the smaller excursion."""
    q7 = float(env.data.qpos[env.arm_qpos[6]])
    lo, hi = env.model.jnt_range[env.model.joint("joint7").id]
    yaw_now = heading(env.eef_pose()[:3, :3])
    best, best_score = yaw_now + wrap_angle(needle_yaw + np.pi / 2 - yaw_now), np.inf
    for k in range(2):
        g = yaw_now + wrap_angle(needle_yaw + np.pi / 2 + k * np.pi - yaw_now)
        q_grasp, q_end = q7 - (g - yaw_now), q7 - (g + turn - yaw_now)
        if not all(lo + WRIST_MARGIN < q < hi - WRIST_MARGIN for q in (q_grasp, q_end)):
            continue
        score = abs(q_grasp - q7) + abs(q_end - q7)
        if score < best_score:
            best, best_score = g, score
    return best


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation [3, 3] taking unit vector a to unit vector b (never half a turn here)."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    return axis_angle_to_matrix(axis / s * np.arctan2(s, c)) if s > 1e-12 else np.eye(3)


def servo_shaft(env: ManipulationEnv, goal: np.ndarray, direction: np.ndarray, speed: float,
                 rot_gain: float = 0.5) -> np.ndarray:
    """One action [7] moving the measured shaft centre towards `goal` (at most `speed` m) and turning the hand so
    the measured needle points along `direction` (a fraction `rot_gain` of the error per step)."""
    T_eef, T_n = env.eef_pose(), env.object_pose("needle")
    eef, shaft = T_eef[:3, 3], transform_points(T_n, SHAFT_CENTRE)
    pointing = -T_n[:3, 1]  # the tip points along the needle's -y
    R_fix = _rotation_between(pointing, direction)
    R_fix = axis_angle_to_matrix(rot_gain * matrix_to_axis_angle(R_fix))
    shaft_turned = eef + R_fix @ (shaft - eef)  # where the shaft goes when the hand turns about the grip site
    err = goal - shaft_turned
    norm = np.linalg.norm(err)
    if norm > speed:
        err *= speed / norm
    return action_towards(env, eef + err + (shaft_turned - shaft), R_fix @ T_eef[:3, :3], CLOSE)


def _lateral(env: ManipulationEnv, direction: np.ndarray) -> float:
    """Largest distance [m] of the measured tip and shaft centre from the hole's axis line."""
    T_n, T_t = env.object_pose("needle"), env.object_pose("tripod")
    ring = transform_points(T_t, RING_CENTRE)
    worst = 0.0
    for p in (transform_points(T_n, TIP), transform_points(T_n, SHAFT_CENTRE)):
        v = p - ring
        worst = max(worst, float(np.linalg.norm(v - (v @ direction) * direction)))
    return worst


def _grasp_handle(env: ManipulationEnv, rng: np.random.Generator, p_grasp: np.ndarray, R: np.ndarray,
                  speed: float) -> Iterator[np.ndarray]:
    """Approach from above, descend slowly and let the hand come to rest before closing: the 7.6 g needle is
    light enough that fingers closing on a hand still moving down would press its handle into the table."""
    above = p_grasp + np.array([*rng.normal(0, 0.01, 2), rng.uniform(0.06, 0.12)])
    yield from move_to(env, above, R, OPEN, speed)
    yield from pause(env, rng, OPEN)
    yield from move_to(env, p_grasp, R, OPEN, speed * rng.uniform(0.3, 0.5), tol=0.002)
    yield from hold(env, OPEN, int(rng.integers(2, 5)))
    yield from hold(env, CLOSE, int(rng.integers(6, 10)))


def threading_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Grasp the handle, lift and turn the needle to point through the hole, line it up, push it through, let
    go. Per demo: speed, approach and lift heights, via-point, stand-off before the hole, push speed, pauses."""
    speed = rng.uniform(0.012, 0.02)
    TN, TT = env.object_pose("needle"), env.object_pose("tripod")
    d = insertion_direction(TN, TT)
    needle_yaw = heading(TN[:3, :3])
    # the needle's yaw once its tip (its -y) points along d
    turn = wrap_angle(np.arctan2(d[0], -d[1]) - needle_yaw)
    grasp_yaw = _wrist_plan(env, needle_yaw, turn)
    R = rotation_about_z(grasp_yaw) @ R_DOWN
    # grasp the handle about its centre (varied along the shaft's axis), a little above it: the pads reach 8 mm
    # past the grip site and stay off the table
    handle = transform_points(TN, HANDLE_CENTRE + np.array([0.0, rng.uniform(-0.004, 0.004), 0.0]))
    yield from _grasp_handle(env, rng, handle + np.array([0.0, 0.0, rng.uniform(0.005, 0.009)]), R, speed)
    ring = transform_points(TT, RING_CENTRE)
    # lift straight up until the shaft is above the ring's height
    p = env.eef_pose()[:3, 3]
    shaft = transform_points(env.object_pose("needle"), SHAFT_CENTRE)
    lift = ring[2] - shaft[2] + rng.uniform(0.03, 0.06)
    yield from move_to(env, p + np.array([0.0, 0.0, lift]), R, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    # carry and turn: the shaft's centre to a via-point above the line-up pose, the needle turning with the hand
    R_ins = rotation_about_z(grasp_yaw + turn) @ R_DOWN
    standoff = rng.uniform(0.08, 0.1)  # shaft centre before the ring centre: the tip 2-4 cm before the hole
    lineup = ring - standoff * d
    via = lineup + np.array([*rng.normal(0.0, 0.008, 2), rng.uniform(0.02, 0.04)])
    eef, shaft = env.eef_pose()[:3, 3], transform_points(env.object_pose("needle"), SHAFT_CENTRE)
    yield from move_to(env, via - rotation_about_z(turn) @ (shaft - eef), R_ins, CLOSE, speed, rot_speed=0.05,
                       tol=0.006)
    yield from pause(env, rng, CLOSE)
    # down to the hole's height and line the tip up with its axis, watching the needle
    for _ in range(int(rng.integers(8, 12))):
        yield servo_shaft(env, lineup, d, speed * 0.5)
    for _ in range(MAX_ALIGN_STEPS):
        if _lateral(env, d) < ALIGNED:
            break
        yield servo_shaft(env, transform_points(env.object_pose("tripod"), RING_CENTRE) - standoff * d, d, 0.004)
    # push through: the goal runs along the axis (re-measured from the ring each tick) to the ring's centre
    push = rng.uniform(0.003, 0.005)
    depth = standoff
    while depth > 0.0:
        depth = max(depth - push, 0.0)
        ring = transform_points(env.object_pose("tripod"), RING_CENTRE)
        yield servo_shaft(env, ring - depth * d, d, 2 * push)
    for _ in range(int(rng.integers(12, 18))):
        ring = transform_points(env.object_pose("tripod"), RING_CENTRE)
        yield servo_shaft(env, ring, d, push)
    yield from pause(env, rng, CLOSE)
    # let go (the needle stays threaded, hanging in the ring) and back off upwards
    yield from hold(env, OPEN, int(rng.integers(6, 10)))
    T = env.eef_pose()
    yield from move_to(env, T[:3, 3] + np.array([0.0, 0.0, rng.uniform(0.05, 0.1)]), T[:3, :3], OPEN, speed)
