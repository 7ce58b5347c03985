"""The tasks' success predicates (robosuite's checks) on hand-built states, just inside and just outside each
threshold, and the grasp that must have let go."""

from __future__ import annotations

import mujoco
import numpy as np

from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.factory import make_env
from tests.layouts import place_body

TABLE_Z = 0.8  # Stack's table top; Square's is 0.82 (env.task.table_z)



def _stack_scene(env: ManipulationEnv, offset_a: np.ndarray, yaw_a: float = 0.3) -> bool:
    """Cube B on the table far from the gripper, cube A at B's centre + offset; success after mj_forward."""
    env.reset(seed=0)
    half_a, half_b = 0.02, 0.025
    pb = np.array([0.12, 0.12, TABLE_Z + half_b])
    place_body(env, "cubeB", pb, 0.0)
    place_body(env, "cubeA", pb + offset_a + [0, 0, half_a + half_b - 1e-4], yaw_a)
    mujoco.mj_forward(env.model, env.data)
    assert np.linalg.norm(env.eef_pose()[:3, 3] - pb) > 0.15, "the gripper should be away from the cubes"
    return env.is_success()


def test_stack_success_predicate() -> None:
    """robosuite's Stack check: A not grasped, A's centre above z = 0.84, A touching B."""
    env = make_env("stack")
    assert _stack_scene(env, np.zeros(3)), "cube A resting on cube B is a success"
    assert _stack_scene(env, np.array([0.01, -0.01, 0.0])), "slightly off-centre still counts"
    # touching B's top but hanging off its edge: robosuite counts it (A's centre is at z 0.87)
    assert _stack_scene(env, np.array([0.035, 0.0, 0.0]))
    # beside B on the table, touching its side: A's centre at z 0.82, not above 0.84
    assert not _stack_scene(env, np.array([0.045 - 1e-4, 0.0, -0.0499]))
    # floating 3 cm above B, not touching it
    assert not _stack_scene(env, np.array([0.0, 0.0, 0.03]))


def test_stack_success_needs_the_gripper_to_let_go() -> None:
    """Cube A on B but held between the pads: not yet a success (robosuite: the gripper has released)."""
    env = make_env("stack")
    env.reset(seed=0)
    pb = np.array([0.12, 0.12, TABLE_Z + 0.025])
    place_body(env, "cubeB", pb)
    place_body(env, "cubeA", pb + [0, 0, 0.045 - 1e-4])
    mujoco.mj_forward(env.model, env.data)
    assert env.is_success()
    # bring the hand down over cube A with the fingers across it and close them on it
    p_above = env.object_pose("cubeA")[:3, 3]
    R_down = np.diag([1.0, -1.0, -1.0])
    for p in (p_above + [0, 0, 0.08], p_above + [0, 0, 0.003]):
        for _ in range(30):
            env.step_target(p, R_down, -1.0)
    for _ in range(12):
        env.step_target(p_above + [0, 0, 0.003], R_down, 1.0)
    assert env.is_grasping("cubeA"), f"set-up failed: not grasping (eef at {env.eef_pose()[:3, 3]})"
    assert not env.is_success()
    assert env.datagen_info()["subtask_term_signals"]["grasp"] == 1.0


def _square_scene(env: ManipulationEnv, nut: np.ndarray, peg_xy: np.ndarray | None = None) -> bool:
    """Nut (and optionally the peg) placed by hand; success evaluated after mj_forward."""
    if peg_xy is not None:
        env.data.mocap_pos[env.model.body("peg").mocapid[0]][:2] = peg_xy
    place_body(env, "nut", nut)
    mujoco.mj_forward(env.model, env.data)
    return env.is_success()


def test_square_success_predicate() -> None:
    """robosuite's on-peg check (|dx|, |dy| < 0.03 from the peg's axis, nut below z = 0.87) and release
    check (grip site more than 0.0424 m from the nut's centre), just inside and just outside each threshold."""
    env = make_env("square")
    env.reset(seed=0)
    z_table = env.task.table_z
    assert z_table == 0.82
    peg = env.object_pose("peg")[:3, 3]
    assert _square_scene(env, np.array([peg[0], peg[1], z_table + 0.01])), "the nut down on the peg"
    for dx, dy, ok in ((0.0295, 0.0, True), (0.0305, 0.0, False), (0.0, -0.0295, True), (0.0, -0.0305, False)):
        assert _square_scene(env, np.array([peg[0] + dx, peg[1] + dy, 0.85])) == ok, (dx, dy)
    assert _square_scene(env, np.array([peg[0], peg[1], 0.8695]))
    assert not _square_scene(env, np.array([peg[0], peg[1], 0.8705])), "the nut held up on the peg"
    assert not _square_scene(env, np.array([peg[0] - 0.15, peg[1], z_table + 0.01])), "beside the peg"
    # the release check: bring the grip site down, then put nut and peg 0.0415 / 0.0430 m from it
    R_down = np.diag([1.0, -1.0, -1.0])
    for _ in range(60):
        env.step_target(np.array([0.0, 0.0, 0.905]), R_down, -1.0)
    eef = env.eef_pose()[:3, 3]
    for d, ok in ((0.0415, False), (0.0430, True)):
        nut = eef + np.array([0.0, 0.0, -0.04])
        nut[0] += np.sqrt(d**2 - 0.04**2)
        assert nut[2] < 0.87
        assert _square_scene(env, nut, peg_xy=nut[:2]) == ok, f"grip site {d} m from the nut"
