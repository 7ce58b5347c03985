"""The ThreePieceAssembly demonstrator: grasp piece 1 by its ridge, lower its plate into the base's hole, let go;
grasp piece 2 by its knob, turn its slot onto the ridge, lower it over the ridge, let go.

Both insertions are closed loop on the measured piece (a teleoperator watching the part, not the hand): the hand
is moved by the piece's position and yaw error, so a piece that turned or slipped in the fingers still goes in.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.demos.motion import (
    CLOSE,
    OPEN,
    R_DOWN,
    action_towards,
    grasp_from_above,
    hold,
    move_to,
    nearest_symmetric_yaw,
    pause,
    wrap_angle,
)
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.three_piece_assembly import (
    BASE_HALF_H,
    PIECE_1_HALF_H,
    PIECE_1_RIDGE,
    PIECE_2_HALF_H,
    TABLE_Z,
)
from mgtorch.geometry_np import heading, rotation_about_z

WRIST_MARGIN = 0.35  # rad kept between the planned joint-7 angle and its stops
FAR_X = 0.12  # m: beyond this the hand grasps the ridge nearer its robot-side end (the far corners are at reach)


def _yaw(env: ManipulationEnv, body: str) -> float:
    return float(heading(env.object_pose(body)[:3, :3]))


def _wrist_ok(env: ManipulationEnv, yaws: list[float]) -> bool:
    """Whether joint 7 stays off its stops at each hand yaw (pointing down, joint 7 turns against the yaw)."""
    q7 = float(env.data.qpos[env.arm_qpos[6]])
    lo, hi = env.model.jnt_range[env.model.joint("joint7").id]
    yaw_now = float(heading(env.eef_pose()[:3, :3]))
    return all(lo + WRIST_MARGIN < q7 - (y - yaw_now) < hi - WRIST_MARGIN for y in yaws)


def _plan_yaws(env: ManipulationEnv, piece_yaw: float, grasp_offset: float, period: float, turn: float
               ) -> tuple[float, float]:
    """(grasp yaw, yaw to put the piece in with) of the hand: of the grasps `period` apart, the nearest whose
    turn keeps the wrist in range (a quarter or half turn more when it does not)."""
    yaw_now = float(heading(env.eef_pose()[:3, :3]))
    first = nearest_symmetric_yaw(piece_yaw + grasp_offset, yaw_now, period)
    for k in (0, 1, -1, 2, -2):
        g = first + k * period
        if _wrist_ok(env, [g, g + turn]):
            return g, g + turn
    return first, first + turn


def servo_piece(env: ManipulationEnv, body: str, goal: np.ndarray, goal_yaw: float, period: float, speed: float,
                tol: float = 0.003, max_steps: int = 40, rot_speed: float = 0.04) -> Iterator[np.ndarray]:
    """Move a grasped piece's measured position to `goal` [3] and its yaw to `goal_yaw` (modulo `period`, the
    target's symmetry), re-measured every tick, until the piece is within `tol` m of the goal and 1 degree of
    the yaw (or `max_steps` pass); the hand keeps pointing down."""
    for _ in range(max_steps):
        T = env.eef_pose()
        err = goal - env.object_pose(body)[:3, 3]
        yaw_err = wrap_angle(goal_yaw - _yaw(env, body))
        yaw_err -= period * np.round(yaw_err / period)
        norm = np.linalg.norm(err)
        if norm < tol and abs(yaw_err) < np.radians(1.0):
            return
        if norm > speed:
            err *= speed / norm
        yaw_err = float(np.clip(yaw_err, -rot_speed, rot_speed))
        R = rotation_about_z(float(heading(T[:3, :3])) + yaw_err) @ R_DOWN
        yield action_towards(env, T[:3, 3] + err, R, CLOSE)


def _carry_over(env: ManipulationEnv, rng: np.random.Generator, body: str, target_xy: np.ndarray, z_piece: float,
                hand_yaw: float, speed: float) -> Iterator[np.ndarray]:
    """Carry a grasped piece to above `target_xy` at height `z_piece` (its centre), turning the hand to
    `hand_yaw`; the piece turns with the hand about the grip site."""
    eef, p = env.eef_pose(), env.object_pose(body)[:3, 3]
    turn = wrap_angle(hand_yaw - float(heading(eef[:3, :3])))
    via = np.array([*target_xy, z_piece]) + np.array([*rng.normal(0, 0.006, 2), 0.0])
    yield from move_to(env, via - rotation_about_z(turn) @ (p - eef[:3, 3]), rotation_about_z(hand_yaw) @ R_DOWN,
                       CLOSE, speed, tol=0.01)


def _release_and_lift(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Open the fingers, then take the hand straight up out of the assembly before moving on: fingers still
    beside piece 1's ridge would tip it out of the hole on the way to piece 2."""
    yield from hold(env, OPEN, int(rng.integers(1, 3)))
    eef = env.eef_pose()
    yield from move_to(env, eef[:3, 3] + np.array([0, 0, rng.uniform(0.08, 0.1)]), eef[:3, :3], OPEN,
                       rng.uniform(0.02, 0.025))


def three_piece_assembly_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    speed = rng.uniform(0.012, 0.02)
    base_top = env.object_pose("base")[2, 3] + BASE_HALF_H

    # --- piece 1: fingers across the ridge (its local x), grasped near its middle ---------------------------
    T1 = env.object_pose("piece_1")
    yaw1, yaw_base = _yaw(env, "piece_1"), _yaw(env, "base")
    # the plate is square and so is the hole: it goes in at any quarter turn of the base
    turn1 = wrap_angle(nearest_symmetric_yaw(yaw_base, yaw1, np.pi / 2) - yaw1)
    g1, put1 = _plan_yaws(env, yaw1, -np.pi / 2, np.pi, turn1)
    along = rng.uniform(-0.01, 0.01)
    ridge_dir = T1[:3, 1]  # the ridge runs along piece 1's local y
    if T1[0, 3] > FAR_X:  # near the far edge: take the ridge's robot-side half, within reach
        along -= 0.02 * np.sign(ridge_dir[0])
    grip = T1[:3, 3] + along * ridge_dir + np.array([0, 0, rng.uniform(0.02, 0.03)])
    yield from grasp_from_above(env, rng, grip, rotation_about_z(g1) @ R_DOWN, speed)
    p1 = env.object_pose("piece_1")[:3, 3]
    eef = env.eef_pose()[:3, 3]
    # lift the plate clear of the base's frame
    lift_to = base_top + PIECE_1_HALF_H + rng.uniform(0.04, 0.07)
    yield from move_to(env, eef + np.array([0, 0, lift_to - p1[2]]), rotation_about_z(g1) @ R_DOWN, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    base = env.object_pose("base")[:3, 3]
    yield from _carry_over(env, rng, "piece_1", base[:2], lift_to, put1, speed)
    z_rest1 = TABLE_Z + PIECE_1_HALF_H
    # line the plate up over the hole, bring it down to the rim, then in (the table stops it)
    for z, tol in ((lift_to, 0.003), (base_top + PIECE_1_HALF_H + 0.008, 0.002), (z_rest1, 0.003)):
        yield from servo_piece(env, "piece_1", np.array([base[0], base[1], z]), yaw_base, np.pi / 2,
                               speed * 0.5, tol)
    yield from _release_and_lift(env, rng)
    yield from pause(env, rng, OPEN)

    # --- piece 2: fingers across the knob, the slot turned onto the ridge ------------------------------------
    T2 = env.object_pose("piece_2")
    yaw2, yaw1 = _yaw(env, "piece_2"), _yaw(env, "piece_1")
    # piece 2's slot and piece 1's ridge both run along their local y; each piece is the same after a half turn
    turn2 = wrap_angle(nearest_symmetric_yaw(yaw1, yaw2, np.pi) - yaw2)
    g2, put2 = _plan_yaws(env, yaw2, -np.pi / 2, np.pi / 2, turn2)
    grip = T2[:3, 3] + np.array([*rng.normal(0, 0.002, 2), PIECE_2_HALF_H - rng.uniform(0.022, 0.028)])
    yield from grasp_from_above(env, rng, grip, rotation_about_z(g2) @ R_DOWN, speed)
    p2 = env.object_pose("piece_2")[:3, 3]
    eef = env.eef_pose()[:3, 3]
    ridge_top = env.object_pose("piece_1")[2, 3] + PIECE_1_RIDGE[3]
    lift_to = ridge_top + PIECE_2_HALF_H + rng.uniform(0.04, 0.06)
    yield from move_to(env, eef + np.array([0, 0, lift_to - p2[2]]), rotation_about_z(g2) @ R_DOWN, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    p1 = env.object_pose("piece_1")[:3, 3]
    yield from _carry_over(env, rng, "piece_2", p1[:2], lift_to, put2, speed)
    goal_yaw2 = _yaw(env, "piece_1")
    z_rest2 = env.object_pose("base")[2, 3] + BASE_HALF_H + PIECE_2_HALF_H
    # line the slot up over the ridge, lower the walls to just above it, then down over it onto the frame
    for z, tol in ((lift_to, 0.003), (ridge_top + PIECE_2_HALF_H + 0.008, 0.002), (z_rest2, 0.003)):
        yield from servo_piece(env, "piece_2", np.array([p1[0], p1[1], z]), goal_yaw2, np.pi, speed * 0.5, tol)
    yield from _release_and_lift(env, rng)
