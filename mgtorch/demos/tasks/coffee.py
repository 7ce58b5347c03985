"""The Coffee demonstrator: grasp the pod by its upper part, carry it over the holder, lower it into the holder's
mouth and let it drop in, then reach behind the open lid and push it forward past upright, so that it falls shut."""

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
    servo_object,
)
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.coffee import (
    HOLDER_HALF_HEIGHT,
    HOLDER_IN_MACHINE,
    LID_HINGE_IN_MACHINE,
    LID_LENGTH,
    POD_HALF,
)
from mgtorch.geometry_np import heading, rotation_about_z

PAD_BELOW_SITE = 0.008  # the finger pads reach this far past the grip site
LID_TOP_OPEN = LID_HINGE_IN_MACHINE[2] + LID_LENGTH * np.sin(np.pi / 3) + 0.005  # highest point of the open lid


def coffee_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """The fingers close across the machine's width (its local x), so that the hand, 19 cm wide along the
    fingers, passes beside the open lid rather than into it; the same hand yaw serves the push."""
    speed = rng.uniform(0.012, 0.02)
    TM = env.object_pose("coffee_machine")
    R_m, p_m = TM[:3, :3], TM[:3, 3]

    def world(p_local: np.ndarray) -> np.ndarray:
        return R_m @ p_local + p_m

    yaw = nearest_symmetric_yaw(heading(R_m) + np.pi / 2, heading(env.eef_pose()[:3, :3]), np.pi)
    R = rotation_about_z(yaw) @ R_DOWN
    pod = env.object_pose("coffee_pod")[:3, 3]
    # grasp the pod's upper part: the pads (reaching 8 mm past the site) must stay above the holder's rim while
    # the pod's lower half goes into it
    grip_above_centre = rng.uniform(0.010, 0.014)
    yield from grasp_from_above(env, rng, pod + np.array([0.0, 0.0, grip_above_centre]), R, speed)

    holder = world(HOLDER_IN_MACHINE)
    rim = holder[2] + HOLDER_HALF_HEIGHT
    # lift until the pod's bottom clears the rim by a few centimetres, then carry it over the holder
    hover = rim + POD_HALF[2] + rng.uniform(0.03, 0.06)  # pod centre height
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, np.array([p[0], p[1], hover + grip_above_centre]), R, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    via = np.array([holder[0], holder[1], hover]) + np.append(rng.normal(0, 0.01, 2), 0.0)
    eef, pp = env.eef_pose()[:3, 3], env.object_pose("coffee_pod")[:3, 3]
    yield from move_to(env, eef + via - pp, R, CLOSE, speed, tol=0.006)
    # line the pod up over the holder's axis (closed loop on the measured pod), then lower it into the mouth
    # until the pads are just above the rim, and let go: the taper guides it down onto the floor
    yield from servo_object(env, "coffee_pod", np.array([holder[0], holder[1], hover]), R, CLOSE, 12, speed * 0.5)
    yield from pause(env, rng, CLOSE)
    release = rim + PAD_BELOW_SITE + rng.uniform(0.002, 0.005) - grip_above_centre  # pod centre height
    yield from servo_object(env, "coffee_pod", np.array([holder[0], holder[1], release]), R, CLOSE, 20,
                            speed * 0.4)
    yield from hold(env, OPEN, int(rng.integers(6, 10)))

    # up above the open lid, back behind it (over the machine's body), down, then push it forward past upright
    z_above = p_m[2] + LID_TOP_OPEN + PAD_BELOW_SITE + rng.uniform(0.03, 0.05)
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, np.array([p[0], p[1], z_above]), R, OPEN, speed)
    z_push = rng.uniform(0.15, 0.165)  # machine frame: the pads 4 cm above the body, on the lid's upper half
    behind = world(np.array([rng.normal(0, 0.004), rng.uniform(-0.05, -0.035), 0.0]))
    yield from move_to(env, np.array([behind[0], behind[1], z_above]), R, CLOSE, speed)
    yield from pause(env, rng, CLOSE)
    yield from move_to(env, np.array([behind[0], behind[1], p_m[2] + z_push]), R, CLOSE, speed * 0.7)
    past = world(np.array([rng.normal(0, 0.004), rng.uniform(0.09, 0.11), z_push]))
    yield from move_to(env, past, R, CLOSE, speed * rng.uniform(0.4, 0.6))
    yield from hold(env, CLOSE, int(rng.integers(8, 14)))
    p = env.eef_pose()[:3, 3]
    yield from move_to(env, p + np.array([0.0, 0.0, rng.uniform(0.05, 0.1)]), R, CLOSE, speed)
