"""Object symmetry in generation: of an n-fold symmetric object's equivalent frames, selection and every
adapter use the one closest to the source's (checked against brute force over the turns and against the
invariant: a cube turned by a quarter turn is the same cube, so the transformed targets do not change)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mgtorch.adapt.registry import get_adapter
from mgtorch.datagen.selection import nearest_symmetric_frame, pose_distance, symmetry_turns
from mgtorch.envs.base import ManipulationEnv
from mgtorch.geometry import axis_angle_to_matrix
from mgtorch.geometry_np import rotation_angle


def yaw_pose(yaw: float, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(torch.tensor([0.0, 0.0, yaw], dtype=torch.float64)).numpy()
    T[:3, 3] = xyz
    return T


def test_turns_are_rotations_about_z() -> None:
    turns = symmetry_turns(4)
    for k, T in enumerate(turns):
        np.testing.assert_allclose(T, yaw_pose(k * np.pi / 2), atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_nearest_frame_is_the_brute_force_minimum(n: int) -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        T_cur, T_ref = yaw_pose(rng.uniform(-np.pi, np.pi), rng.normal(size=3)), yaw_pose(rng.uniform(-np.pi, np.pi))
        turn = nearest_symmetric_frame(T_cur, T_ref, n)
        best = min(rotation_angle((T_cur @ t)[:3, :3], T_ref[:3, :3]) for t in symmetry_turns(n))
        assert rotation_angle((T_cur @ turn)[:3, :3], T_ref[:3, :3]) == pytest.approx(best, abs=1e-12)
        assert rotation_angle((T_cur @ turn)[:3, :3], T_ref[:3, :3]) <= np.pi / n + 1e-12
        np.testing.assert_allclose((T_cur @ turn)[:3, 3], T_cur[:3, 3])  # a turn in place: the position stays


def test_symmetric_distance_ignores_quarter_turns_of_a_cube() -> None:
    src = np.stack([yaw_pose(0.3, (0.1, 0.0, 0.8)), yaw_pose(1.2, (0.0, 0.1, 0.8))])
    cur = yaw_pose(0.3 + np.pi / 2, (0.1, 0.0, 0.8))
    plain = pose_distance(src, cur, 1.0, 1.0)
    sym = pose_distance(src, cur, 1.0, 1.0, symmetry=4)
    assert plain[0] == pytest.approx(np.pi / 2) and sym[0] == pytest.approx(0.0, abs=1e-7)
    # 1.2 vs 0.3 + pi/2 = 1.87 rad: 0.67 apart as they are, 0.9 after a quarter turn back: the 0.67 counts
    assert sym[1] == pytest.approx(0.1 * np.sqrt(2) + (0.3 + np.pi / 2 - 1.2), abs=1e-7)


@pytest.mark.parametrize("name", ["transform", "dmp"])
def test_targets_do_not_change_when_the_cube_is_turned_a_quarter(name: str) -> None:
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=3)
    T_obj_src = env.object_pose("cubeA")
    targets = np.repeat(env.last_target[None], 12, axis=0)
    targets[:, 2, 3] -= np.linspace(0.0, 0.1, 12)
    T_obj_now = T_obj_src @ yaw_pose(np.pi / 2)  # what the body pose reads after a quarter turn
    turn = nearest_symmetric_frame(T_obj_now, T_obj_src, env.task.symmetries["cubeA"])
    np.testing.assert_allclose(T_obj_now @ turn, T_obj_src, atol=1e-12)
    # the DMP re-reads the body every tick: turn the real cube, so it must apply the offset itself
    jid = env.model.body("cubeA").jntadr[0]
    adr = env.model.jnt_qposadr[jid]
    w, x, y, z = env.data.qpos[adr + 3:adr + 7]
    q = np.array([w, x, y, z])
    qz = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    env.data.qpos[adr + 3:adr + 7] = [q[0] * qz[0] - q[3] * qz[3], 0.0, 0.0, q[0] * qz[3] + q[3] * qz[0]]
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    np.testing.assert_allclose(env.object_pose("cubeA"), T_obj_now, atol=1e-9)
    plan = get_adapter(name).plan(targets, T_obj_src, T_obj_now @ turn, "cubeA", turn)
    env.last_target = plan.first_target().copy()
    out = []
    for k in range(len(plan)):
        out.append(plan.target(k, env))
        env.last_target = out[-1].copy()
    np.testing.assert_allclose(np.stack(out)[:, :3, 3], targets[:, :3, 3], atol=2e-3 if name == "dmp" else 1e-9)
    assert max(rotation_angle(np.stack(out)[:, :3, :3], targets[:, :3, :3])) < 0.02
