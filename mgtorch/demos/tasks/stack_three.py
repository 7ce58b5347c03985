"""The StackThree demonstrator: Stack's pick-and-place twice, A onto B, then C onto the A-B tower.

Each pick chooses, of the cube's two grasps (fingers across either pair of faces), the one with the most room
between the open fingers and the nearby cubes, opens the hand only as wide as that room allows and comes in over
the tallest neighbour; each carry lifts the held cube a few centimetres above the top it goes on before moving
over it, then lines its measured centre up over that top and lets go 4 mm above it, as `stack`'s does. Variation
per demo: speed, approach scatter and heights, lift and hover heights, grasp height, pauses.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.demos.motion import (
    CLOSE,
    OPEN,
    R_DOWN,
    hold,
    move_to,
    nearest_symmetric_yaw,
    pause,
)
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.stack import HALF_B
from mgtorch.envs.tasks.stack_three import HALF_A, HALF_C
from mgtorch.geometry_np import heading, rotation_about_z

HALVES = {"cubeA": HALF_A, "cubeB": HALF_B, "cubeC": HALF_C}
PAD_REACH = 0.012  # m: a finger pad's outer face lies this far beyond the finger's opening (panda.xml)
PAD_HALF_WIDTH = 0.009  # m: half the pad's width across the finger axis
PAD_BELOW = 0.008  # m: the pads' tips reach this far below the grip site
MARGIN = 0.005  # m kept between an opening pad and a neighbouring cube
GRASP_ROOM = 0.004  # m kept at least between each open pad and the cube it closes on
MAX_SHIFT = 0.008  # m: how far off the cube's centre line the hand may start its grasp
FAR = 0.08  # m: room along the fingers beyond which a neighbour no longer matters
# the palm (panda.xml's `hand_c`): 19 cm long along the fingers' axis, 5 cm across, centred over the grip site,
# its underside 4.6 cm above it
PALM_HALF = np.array([0.025, 0.095])
PALM_ABOVE = 0.046
# offsets (m) along the pads' width to try, in order, when the palm would come down on a taller neighbour; at
# 1 cm the 18 mm pads still lie wholly on a 4 cm cube's faces
LATERAL_SHIFTS = (0.0, 0.004, -0.004, 0.007, -0.007, 0.01, -0.01)


def rectangles_overlap(c1: np.ndarray, R1: np.ndarray, h1: np.ndarray, c2: np.ndarray, R2: np.ndarray,
                       h2: np.ndarray) -> bool:
    """Whether two rectangles in the plane overlap (separating axis test): centres [2], rotations [2, 2] (columns
    the rectangles' axes in the world), half sizes [2]."""
    d = c2 - c1
    for axis in (*R1.T, *R2.T):
        r1 = np.abs(axis @ R1) @ h1
        r2 = np.abs(axis @ R2) @ h2
        if abs(axis @ d) > r1 + r2:
            return False
    return True


def hand_axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The hand's x and y axes [2] in the world xy for a gripper pointing down at hand yaw `yaw` (the fingers
    open along y)."""
    return np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])


def palm_hits(env: ManipulationEnv, cube: str, others: tuple[str, ...], yaw: float, offset: np.ndarray,
              margin: float = 0.006) -> bool:
    """Whether the palm of a hand grasping `cube` at centre height, hand yaw `yaw` and xy `offset` [2] from the
    cube's centre would come down on one of `others` standing taller than the palm's underside (the A-B tower
    beside cube C)."""
    T = env.object_pose(cube)
    underside = T[2, 3] + PALM_ABOVE
    x, y = hand_axes(yaw)
    centre = T[:2, 3] + offset
    for other in others:
        To = env.object_pose(other)
        if To[2, 3] + HALVES[other] + margin < underside:
            continue
        if rectangles_overlap(centre, np.column_stack([x, y]), PALM_HALF + margin, To[:2, 3], To[:2, :2],
                              np.full(2, HALVES[other])):
            return True
    return False


def finger_room(env: ManipulationEnv, cube: str, others: tuple[str, ...], yaw: float, side: float,
                lateral: float = 0.0) -> float:
    """Free room (m) from `cube`'s centre along the hand's y axis (`side` +1 or -1) at hand yaw `yaw` before a
    finger pad sweeping that way, `lateral` m off the centre along the hand's x axis (its width included), would
    touch one of `others` (FAR if none is that close). Checked against each neighbour's square footprint in its
    own frame, in 1 mm steps."""
    x, y = hand_axes(yaw)
    axis = side * y
    t = np.arange(0.0, FAR, 0.001)
    room = FAR
    for other in others:
        T = env.object_pose(other)
        R2 = T[:2, :2]  # its yaw (the cubes stay flat on the table or on each other)
        for w in (-PAD_HALF_WIDTH, 0.0, PAD_HALF_WIDTH):
            start = env.object_pose(cube)[:2, 3] + (lateral + w) * x
            local = (start + np.outer(t, axis) - T[:2, 3]) @ R2  # sample points in the cube's frame
            inside = np.flatnonzero((np.abs(local) < HALVES[other]).all(axis=1))
            if inside.size:
                room = min(room, float(t[inside[0]]))
    return room


def grasp_plan(env: ManipulationEnv, cube: str, others: tuple[str, ...], home_yaw: float
               ) -> tuple[float, np.ndarray, float]:
    """How to grasp `cube` from above clear of `others`: hand yaw (rad, about world z), the hand's offset from
    the cube's centre in the world xy [2] and the gripper command while approaching (-1 fully open).

    Of the cube's two grasps (fingers across either pair of faces), taken within a quarter turn of `home_yaw`
    (the hand's yaw at the start of the demo, so the wrist never winds up over the demo), the one with more room
    along the fingers, then the one that turns the hand less; never one that brings the palm down on a taller
    neighbour when the other does not. A careful operator slides the grasp along the pads' width until the palm
    clears such a neighbour, opens the hand only as far as the room allows and starts a little off centre along
    the fingers, away from a close neighbour (the closing fingers centre the cube between them again)."""
    hand_yaw = heading(env.eef_pose()[:3, :3])
    cube_yaw = heading(env.object_pose(cube)[:3, :3])
    full = env.cfg.controller.gripper_open
    best, best_score = (home_yaw, np.zeros(2), full), np.inf
    for k in range(2):
        yaw = nearest_symmetric_yaw(cube_yaw + k * np.pi / 2, home_yaw, np.pi)
        x, y = hand_axes(yaw)
        lateral = next((s for s in LATERAL_SHIFTS if not palm_hits(env, cube, others, yaw, s * x)), 0.0)
        pos, neg = (finger_room(env, cube, others, yaw, side, lateral) for side in (1.0, -1.0))
        shift = float(np.clip((pos - neg) / 2, -MAX_SHIFT, MAX_SHIFT))  # towards the side with more room
        opening = min(pos - shift, neg + shift) - PAD_REACH - MARGIN
        opening = float(np.clip(opening, HALVES[cube] + GRASP_ROOM + abs(shift), full))
        # what is left between an open pad's outer face and the nearest neighbour
        left = min(pos - shift, neg + shift) - opening - PAD_REACH
        offset = lateral * x + shift * y
        # room first; then a grasp that needs no sliding over one that does (3 mm outweigh a quarter turn)
        score = (-min(left, 0.02) + 0.005 * abs(yaw - hand_yaw) + 3.0 * abs(lateral)
                 + float(palm_hits(env, cube, others, yaw, offset)))
        if score < best_score:
            best, best_score = (yaw, offset, opening), score
    yaw, offset, opening = best
    return yaw, offset, 1.0 - 2.0 * opening / full


def pick(env: ManipulationEnv, rng: np.random.Generator, cube: str, others: tuple[str, ...], home_yaw: float,
         speed: float) -> Iterator[np.ndarray]:
    """Grasp `cube` (at its centre height or a little above) with the fingers clear of `others`: approach from
    above (a centimetre of lateral scatter), descend slowly, close, wait for the fingers."""
    yaw, offset, g_open = grasp_plan(env, cube, others, home_yaw)
    R = rotation_about_z(yaw) @ R_DOWN
    # at or a few mm above the centre: the descent overshoots its target by up to ~8 mm, and the pads' tips,
    # 8 mm below the grip site, should not reach the table
    p_grasp = env.object_pose(cube)[:3, 3] + np.array([*offset, rng.uniform(0.0, 0.006)])
    above = p_grasp + np.array([*rng.normal(0, 0.01, 2), rng.uniform(0.06, 0.12)])
    # come in with the pads' tips a few centimetres over every neighbour's top (the A-B tower stands 9 cm tall)
    tops = max(env.object_pose(other)[2, 3] + HALVES[other] for other in others)
    above[2] = max(above[2], tops + PAD_BELOW + rng.uniform(0.02, 0.04))
    yield from move_to(env, above, R, g_open, speed)
    yield from pause(env, rng, g_open)
    yield from move_to(env, p_grasp, R, g_open, speed * rng.uniform(0.4, 0.7), tol=0.003)
    yield from hold(env, CLOSE, int(rng.integers(6, 10)))


def place_on(env: ManipulationEnv, rng: np.random.Generator, held: str, base: str, home_yaw: float,
             speed: float) -> Iterator[np.ndarray]:
    """Lift the grasped `held` cube 4-9 cm above `base`'s top, carry it over `base` with its faces turned to
    `base`'s (of the four, the one nearest the hand's home yaw), lower it to 4 mm above and let go; then back off
    upwards."""
    R_now = env.eef_pose()[:3, :3]
    top = env.object_pose(base)[2, 3] + HALVES[base]  # z of the surface the held cube goes on
    # lift straight up until the held cube's bottom clears that surface, then carry (the straight line over to
    # the base stays above both ends, so the cube never sweeps through the tower)
    eef, ph = env.eef_pose()[:3, 3], env.object_pose(held)[:3, 3]
    carry = top + HALVES[held] + rng.uniform(0.04, 0.09)
    yield from move_to(env, eef + np.array([0.0, 0.0, carry - ph[2]]), R_now, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    TB = env.object_pose(base)
    R_place = rotation_about_z(nearest_symmetric_yaw(heading(TB[:3, :3]), home_yaw, np.pi / 2)) @ R_DOWN
    # closed loop on the held cube's measured position: over the base, then 4 mm above its top
    for height, sp in ((rng.uniform(0.03, 0.06), speed), (0.004, speed * 0.5)):
        eef, ph = env.eef_pose()[:3, 3], env.object_pose(held)[:3, 3]
        goal = TB[:3, 3] + np.array([0.0, 0.0, HALVES[base] + HALVES[held] + height])
        yield from move_to(env, eef + goal - ph, R_place, CLOSE, sp, tol=0.003)
    yield from hold(env, OPEN, int(rng.integers(5, 9)))
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0, 0, rng.uniform(0.05, 0.09)]), R_place, OPEN, speed)
    yield from pause(env, rng, OPEN)


def stack_three_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Delta actions [7] of one demo: A onto B, then C onto A (the picks keep clear of the other cubes)."""
    speed = rng.uniform(0.012, 0.022)
    home_yaw = heading(env.eef_pose()[:3, :3])
    yield from pick(env, rng, "cubeA", ("cubeB", "cubeC"), home_yaw, speed)
    yield from place_on(env, rng, "cubeA", "cubeB", home_yaw, speed)
    yield from pick(env, rng, "cubeC", ("cubeA", "cubeB"), home_yaw, speed)
    yield from place_on(env, rng, "cubeC", "cubeA", home_yaw, speed)
