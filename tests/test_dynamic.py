"""DynaMimicGen in generation: the DMP adapter against the segment transform in a static scene (it must
reproduce it), its goal following an object that moves mid-segment (where the transform cannot), the two frames
it may integrate in (`adapt.frame`: object, world) against each other, and a small
`generate.py adapt=dmp task.perturb=dynamic` run end to end whose demos replay to success in the moving scene.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest
import torch

from mgtorch.adapt.dmp_adapter import CONTROL_DT
from mgtorch.adapt.registry import get_adapter
from mgtorch.envs.base import ManipulationEnv
from mgtorch.geometry import axis_angle_to_matrix
from tests.sources import recorded_source

REPO = Path(__file__).resolve().parents[1]


def rotation_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


@pytest.fixture()
def segment() -> tuple[ManipulationEnv, np.ndarray, np.ndarray, np.ndarray]:
    """A stack env in the scene of seed 1, cube A's pose in the scene of seed 0 and a 30-step source segment
    that descends towards that cube while turning (what a grasp approach does)."""
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    T_obj_src = env.object_pose("cubeA")
    env.reset(seed=1)
    T_obj_now = env.object_pose("cubeA")
    steps = 30
    R_step = axis_angle_to_matrix(torch.tensor([0.0, 0.0, 0.015], dtype=torch.float64)).numpy()
    targets = np.repeat(env.last_target[None], steps, axis=0)
    end = T_obj_src[:3, 3] + [0.0, 0.0, 0.01]
    s = 0.5 - 0.5 * np.cos(np.pi * np.linspace(0, 1, steps))  # eased, like the demonstrator's lines
    for k in range(steps):
        targets[k, :3, 3] = targets[0, :3, 3] + s[k] * (end - targets[0, :3, 3])
        if k:
            targets[k, :3, :3] = R_step @ targets[k - 1, :3, :3]
    return env, targets, T_obj_src, T_obj_now


def run_plan(plan, env: ManipulationEnv, on_tick=None) -> np.ndarray:
    """Targets of every tick, with the commanded pose following the plan as the generator's execution does."""
    env.last_target = plan.first_target().copy()  # the transit ends on the first target
    out = []
    for k in range(len(plan)):
        if on_tick is not None:
            on_tick(k)
        out.append(plan.target(k, env))
        env.last_target = out[-1].copy()
    return np.stack(out)


def test_dmp_reproduces_the_transform_in_a_static_scene(segment) -> None:
    env, targets, T_obj_src, T_obj_now = segment
    ref = run_plan(get_adapter("transform").plan(targets, T_obj_src, T_obj_now, "cubeA"), env)
    dmp = run_plan(get_adapter("dmp").plan(targets, T_obj_src, T_obj_now, "cubeA"), env)
    pos_err = np.linalg.norm(dmp[:, :3, 3] - ref[:, :3, 3], axis=1)
    rot_err = [rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in zip(dmp, ref, strict=True)]
    # the closed-form fit reproduces a segment to about a millimetre; the object frame keeps the shape intact
    # although the scene turned the approach direction (a world-frame DMP scales per axis and distorts it)
    assert pos_err.max() < 3e-3, pos_err.max()
    assert max(rot_err) < 0.02
    assert pos_err[-1] < 2e-3


def test_dmp_goal_follows_an_object_that_moves_mid_segment(segment) -> None:
    env, targets, T_obj_src, T_obj_now = segment
    shift = np.array([0.05, -0.03, 0.0])  # 5.8 cm in all
    jid = env.model.body("cubeA").jntadr[0]
    adr = env.model.jnt_qposadr[jid]

    def carry(k: int) -> None:  # carried 3 mm per tick during ticks 5..24, as task.perturb=dynamic does
        if 5 <= k < 25:
            env.data.qpos[adr:adr + 3] += shift / 20
            mujoco.mj_forward(env.model, env.data)

    expected_end = env.object_pose("cubeA") @ np.linalg.inv(T_obj_src) @ targets[-1]
    expected_end[:3, 3] += shift
    snapshot = env.get_state()
    dmp = run_plan(get_adapter("dmp").plan(targets, T_obj_src, T_obj_now, "cubeA"), env, carry)
    env.set_state(snapshot)
    transform = run_plan(get_adapter("transform").plan(targets, T_obj_src, T_obj_now, "cubeA"), env, carry)
    assert np.linalg.norm(dmp[-1, :3, 3] - expected_end[:3, 3]) < 3e-3
    assert rotation_angle(dmp[-1, :3, :3].T @ expected_end[:3, :3]) < 0.02
    # the transform was computed at the segment start and ends where the object used to be
    assert np.linalg.norm(transform[-1, :3, 3] - expected_end[:3, 3]) > 0.05
    # no jumps: each tick moves at most the source's own step plus the object's
    src_step = np.linalg.norm(np.diff(targets[:, :3, 3], axis=0), axis=1).max()
    assert np.linalg.norm(np.diff(dmp[:, :3, 3], axis=0), axis=1).max() < src_step + np.linalg.norm(shift) / 20 + 1e-3


def free_joint_qpos(env: ManipulationEnv, body: str) -> int:
    return int(env.model.jnt_qposadr[env.model.body(body).jntadr[0]])


@pytest.mark.parametrize("frame", ["object", "world"])
def test_dmp_tick0_is_the_first_pose_and_the_end_is_the_transformed_goal(segment, frame: str) -> None:
    """Static scene: tick 0 is the plan's first pose (the transit ends there, whatever the controller was last
    given), and the last tick reaches the transformed source end T_obj_now @ T_obj_src^-1 @ T_src[-1]."""
    env, targets, T_obj_src, T_obj_now = segment
    plan = get_adapter("dmp", frame=frame).plan(targets, T_obj_src, T_obj_now, "cubeA")
    env.last_target = plan.first_target().copy()
    env.last_target[:3, 3] += [0.004, -0.003, 0.002]  # a noisy executed target: the DMP starts on the plan
    out = [plan.target(k, env) for k in range(len(plan))]
    np.testing.assert_allclose(out[0], plan.first_target(), atol=1e-12)
    np.testing.assert_allclose(plan.first_target(), T_obj_now @ np.linalg.inv(T_obj_src) @ targets[0], atol=1e-12)
    goal = T_obj_now @ np.linalg.inv(T_obj_src) @ targets[-1]
    assert np.linalg.norm(out[-1][:3, 3] - goal[:3, 3]) < 2e-3
    assert rotation_angle(out[-1][:3, :3].T @ goal[:3, :3]) < 0.02


def test_world_frame_dmp_bends_towards_a_goal_that_jumps_where_the_object_frame_re_anchors(segment) -> None:
    """The cube jumps 7.2 cm at tick 15. In the object frame the whole motion moves with it in one tick; in the
    world frame the spring-damper turns towards the new goal: no tick moves more than the source's own step plus
    the peak velocity of a critically damped spring answering a goal step D (D omega / e with omega = alpha /
    (2 tau)), and it still ends on the new goal."""
    env, targets, T_obj_src, T_obj_now = segment
    jump = np.array([0.06, -0.04, 0.0])
    adr = free_joint_qpos(env, "cubeA")
    snapshot = env.get_state()

    def move(k: int) -> None:
        if k == 15:
            env.data.qpos[adr:adr + 3] += jump
            mujoco.mj_forward(env.model, env.data)

    out = {}
    for frame in ("object", "world"):
        env.set_state(snapshot)
        out[frame] = run_plan(get_adapter("dmp", frame=frame).plan(targets, T_obj_src, T_obj_now, "cubeA"), env,
                              move)
    goal = env.object_pose("cubeA") @ np.linalg.inv(T_obj_src) @ targets[-1]
    src_step = np.linalg.norm(np.diff(targets[:, :3, 3], axis=0), axis=1).max()
    steps = {f: np.linalg.norm(np.diff(o[:, :3, 3], axis=0), axis=1) for f, o in out.items()}
    assert steps["object"].max() > 0.9 * np.linalg.norm(jump)  # re-anchored: the jump in one tick
    cfg = get_adapter("dmp").config
    tau = (len(targets) - 1) * CONTROL_DT
    spring = CONTROL_DT * np.linalg.norm(jump) * cfg.alpha / (2 * tau) / np.e
    assert steps["world"].max() < src_step + spring, (steps["world"].max(), src_step, spring)
    for frame, tol in (("object", 1e-4), ("world", 2e-3)):
        assert np.linalg.norm(out[frame][-1, :3, 3] - goal[:3, 3]) < tol, frame
    # before the jump the two are the same motion (a straight approach: the per-axis scaling leaves it alone)
    np.testing.assert_allclose(out["world"][:15], out["object"][:15], atol=1e-4)


@pytest.mark.parametrize("where", ["at the world origin", "translated, axes parallel to the world's"])
def test_dmp_frames_coincide_when_the_object_frame_is_the_world_frame(segment, where: str) -> None:
    """With the object's axes those of the world (and the object static), integrating in its frame or in the
    world's is the same dynamical system, shifted: the targets agree to rounding."""
    env, targets, _, _ = segment
    adr = free_joint_qpos(env, "cubeA")
    p_src, p_now = (np.zeros(3), np.zeros(3)) if where.startswith("at") else \
        (np.array([0.05, -0.02, 0.82]), np.array([-0.03, 0.06, 0.82]))
    env.data.qpos[adr:adr + 7] = [*p_now, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(env.model, env.data)
    T_obj_now = env.object_pose("cubeA")
    T_obj_src = np.eye(4)
    T_obj_src[:3, 3] = p_src
    np.testing.assert_allclose(T_obj_now[:3, :3], np.eye(3), atol=1e-12)
    out = {frame: run_plan(get_adapter("dmp", frame=frame).plan(targets, T_obj_src, T_obj_now, "cubeA"), env)
           for frame in ("object", "world")}
    np.testing.assert_allclose(out["world"], out["object"], atol=1e-9)


@pytest.mark.slow
def test_generate_dmp_in_a_dynamic_scene_end_to_end(tmp_path_factory: pytest.TempPathFactory) -> None:
    source = recorded_source(tmp_path_factory, "stack")
    out = tmp_path_factory.mktemp("dynamic") / "run"
    proc = subprocess.run([sys.executable, "generate.py", f"source={source}", f"out={out}", "progress=false",
                           f"hydra.run.dir={out.parent / 'hydra'}", "adapt=dmp", "task.perturb=dynamic",
                           "num_demos=3", "seed=0"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    stats = json.loads((out / "stats.json").read_text())
    assert (stats["adapt"], stats["perturb"], stats["num_success"]) == ("dmp", "dynamic", 3)
    assert stats["num_attempts"] >= 3
    env = ManipulationEnv(task="stack", variant="D0", perturb="dynamic")
    with h5py.File(out / "demo.hdf5", "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["env_kwargs"]["perturb"] == "dynamic"
        for name in f["data"]:
            g = f["data"][name]
            direction = g.attrs["perturb_dir"]
            assert np.isclose(np.linalg.norm(direction), 1.0)
            env.reset_to(g["initial_state"][()], direction)
            start_a = env.object_pose("cubeA")[:3, 3].copy()
            states, success = g["states"][()], []
            for t, action in enumerate(g["actions"][()]):
                np.testing.assert_array_equal(env.get_state(), states[t], err_msg=f"{name} step {t}")
                success.append(env.step(action)[2])
                if t == 9:  # the cube really is carried along the recorded direction before the grasp
                    moved = env.object_pose("cubeA")[:3, 3] - start_a
                    assert moved[:2] @ direction > 0.005, (name, moved)
            assert success[-1], f"{name} does not replay to success in the moving scene"
