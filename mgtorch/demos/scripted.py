"""Scripted demonstrators: stand-ins for a careful human teleoperator, one per task.

Each script approaches, grasps, transports and places with per-demo variation drawn from `rng`: approach and
lift heights, speeds, small lateral via-point offsets and pauses. They drive the environment's controller with
delta actions at 20 Hz through `mgtorch.demos.motion`. `SCRIPTS`, at the end, maps each task to its script.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from mgtorch.demos.motion import R_DOWN, hold, move_to, nearest_symmetric_yaw, servo_object
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.square import HANDLE_X, PEG_TOP, PEG_Z
from mgtorch.envs.tasks.stack import HALF_A, HALF_B
from mgtorch.geometry_np import heading, rotation_about_z
from mgtorch.registry import Registry

OPEN, CLOSE = -1.0, 1.0


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


Script = Callable[[ManipulationEnv, np.random.Generator], Iterator[np.ndarray]]


def _pause(env: ManipulationEnv, rng: np.random.Generator, gripper: float) -> Iterator[np.ndarray]:
    if rng.random() < 0.4:
        yield from hold(env, gripper, int(rng.integers(1, 6)))


def _grasp(env, rng, p_grasp: np.ndarray, R: np.ndarray, speed: float) -> Iterator[np.ndarray]:
    """Approach from above, descend, close, wait for the fingers."""
    above = p_grasp + np.array([*rng.normal(0, 0.01, 2), rng.uniform(0.06, 0.12)])
    yield from move_to(env, above, R, OPEN, speed)
    yield from _pause(env, rng, OPEN)
    yield from move_to(env, p_grasp, R, OPEN, speed * rng.uniform(0.4, 0.7), tol=0.003)
    yield from hold(env, CLOSE, int(rng.integers(6, 10)))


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
    yield from _grasp(env, rng, p_grasp, R, speed)
    lift = rng.uniform(0.08, 0.14)
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0, 0, lift]), R, CLOSE, speed)
    yield from _pause(env, rng, CLOSE)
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


WRIST_MARGIN = 0.35  # rad kept between the planned joint-7 angle and its stops (the estimate below is rough)


def _square_wrist_plan(env: ManipulationEnv, nut_yaw: float, peg_yaw: float) -> tuple[float, float]:
    """Grasp yaw and turn for the nut that keep the wrist (joint 7, +/-2.9 rad) off its stops.

    The hand grasps the handle with the fingers across it, one of two yaws half a turn apart; the nut goes on
    the peg in one of four yaws (the peg's quarter-turn symmetry), preferably with the handle towards the robot
    (nut yaw ~ pi), which keeps the far side of the ring within reach, else sideways. With the gripper pointing
    down, joint 7 turns against the hand's yaw: q7 ~ q7_now - (yaw - yaw_now). Of the feasible pairs, the one
    with the handle nearest the robot's side, then the smallest wrist excursion.
    """
    q7 = float(env.data.qpos[env.arm_qpos[6]])
    lo, hi = env.model.jnt_range[env.model.joint("joint7").id]
    yaw_now = heading(env.eef_pose()[:3, :3])
    best, best_score = None, np.inf
    for k in range(2):
        g = yaw_now + _wrap(nut_yaw + k * np.pi - yaw_now)  # the hand turns the short way to the grasp
        for j in range(4):
            final = peg_yaw + j * np.pi / 2
            turn = _wrap(final - nut_yaw)
            q_grasp, q_end = q7 - (g - yaw_now), q7 - (g + turn - yaw_now)
            if not all(lo + WRIST_MARGIN < q < hi - WRIST_MARGIN for q in (q_grasp, q_end)):
                continue
            score = abs(_wrap(final - np.pi)) + 0.1 * (abs(q_grasp - q7) + abs(turn))
            if score < best_score:
                best, best_score = (g, turn), score
    if best is None:  # cannot happen for a 2.9 rad wrist (some quarter turn is always in range): keep going
        best = (yaw_now + _wrap(nut_yaw - yaw_now), 0.0)
    return best


def square_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Grasp the handle, carry the nut over the peg with the handle turned towards the robot (keeps the far
    side of the ring within reach), line the ring up with the peg, lower it, let go."""
    speed = rng.uniform(0.012, 0.02)
    TN, TP = env.object_pose("nut"), env.object_pose("peg")
    grasp_yaw, turn = _square_wrist_plan(env, heading(TN[:3, :3]), heading(TP[:3, :3]))
    R = rotation_about_z(grasp_yaw) @ R_DOWN
    # grasp the handle's outer part: centred on the handle, the 18 mm pads would graze the ring's wall
    handle = TN[:3, :3] @ np.array([HANDLE_X + 0.01, 0.0, 0.0]) + TN[:3, 3]
    # the pads reach 8 mm past the grip site: grasp a little above the handle's centre so they stay off the table
    yield from _grasp(env, rng, handle + np.array([0, 0, rng.uniform(0.006, 0.01)]), R, speed)
    p = env.eef_pose()[:3, 3]
    z_top = TP[2, 3] - PEG_Z + PEG_TOP
    # lift until the ring clears the peg's top by a few centimetres
    yield from move_to(env, np.array([p[0], p[1], z_top + rng.uniform(0.04, 0.07)]), R, CLOSE, speed)
    yield from _pause(env, rng, CLOSE)
    R_ins = rotation_about_z(grasp_yaw + turn) @ R_DOWN
    # carry over the peg and turn, then servo the measured ring centre onto the peg axis while lowering
    hover = z_top + rng.uniform(0.03, 0.05)
    eef, pn = env.eef_pose()[:3, 3], env.object_pose("nut")[:3, 3]
    via = np.array([TP[0, 3], TP[1, 3], hover]) + rng.normal(0, 0.01, 3) * [1, 1, 0]
    # the nut turns with the hand about the grasp point: aim the eef where the turned ring lands on `via`
    yield from move_to(env, via - rotation_about_z(turn) @ (pn - eef), R_ins, CLOSE, speed, tol=0.01)
    for z_nut, n in ((hover, 12), (z_top + 0.01, 15), (z_top - rng.uniform(0.04, 0.07), 20)):
        yield from servo_object(env, "nut", np.array([TP[0, 3], TP[1, 3], z_nut]), R_ins, CLOSE, n,
                                speed * 0.5)
    yield from hold(env, OPEN, int(rng.integers(6, 10)))
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0, 0, rng.uniform(0.05, 0.1)]), R_ins, OPEN, speed)


# task name -> its demonstrator
SCRIPTS: Registry[Script] = Registry("demonstrator", {"square": square_script, "stack": stack_script},
                                     unknown="no scripted demonstrator for task {name!r}; available: {choices}")
register_script = SCRIPTS.register
get_script = SCRIPTS.lookup
