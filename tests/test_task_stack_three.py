"""StackThree (mgtorch/envs/tasks/stack_three.py, its demonstrator and its generation) against MimicGen's task.

The success predicate on hand-built states just inside and just outside each threshold; the reset distribution
over 200 resets per variant; the subtask signals in the order MimicGen's decomposition needs; the demonstrator on
seeded D0 episodes; a short transform generation whose demos replay to success from their recorded start states.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import RecordStats, record_source_demos
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.factory import make_env
from mgtorch.envs.tasks.stack_three import StackThree

TABLE_Z = 0.8
HALF = {"cubeA": 0.02, "cubeB": 0.025, "cubeC": 0.02}  # TASKS.md: 4, 5 and 4 cm cubes
RADIUS = {name: h * np.sqrt(2) for name, h in HALF.items()}  # robosuite's horizontal radii
R_DOWN = np.diag([1.0, -1.0, -1.0])
TOUCH = 1e-4  # m of overlap that makes MuJoCo report a contact between two boxes
N_RESETS = 200
NUM_SOURCES = 4


def _place(env: ManipulationEnv, body: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Write a free body's pose (quat w, x, y, z) and zero its velocity."""
    m, d = env.model, env.data
    j = m.body(body).jntadr[0]
    assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    d.qpos[m.jnt_qposadr[j]:m.jnt_qposadr[j] + 7] = [*pos, *quat]
    d.qvel[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = 0.0


def _scene(env: ManipulationEnv, poses: dict[str, np.ndarray | tuple]) -> bool:
    """The cubes placed by hand far from the gripper (a position [3], or a (position, quat wxyz) tuple); the
    task's success after mj_forward."""
    env.reset(seed=0)
    for body, pose in poses.items():
        if isinstance(pose, tuple):
            _place(env, body, *pose)
        else:
            _place(env, body, pose)
    mujoco.mj_forward(env.model, env.data)
    for body in poses:
        assert np.linalg.norm(env.eef_pose()[:3, 3] - env.object_pose(body)[:3, 3]) > 0.12, "gripper too close"
    return env.is_success()


B = np.array([0.12, 0.12, TABLE_Z + HALF["cubeB"]])  # cube B resting on the table
A_ON_B = B + [0, 0, HALF["cubeB"] + HALF["cubeA"] - TOUCH]  # z 0.8699
C_ON_A = A_ON_B + [0, 0, 2 * HALF["cubeA"] - TOUCH]  # z 0.9098


@pytest.fixture(scope="module")
def env() -> ManipulationEnv:
    return make_env("stack_three", "D0")


def test_the_tower_is_a_success_and_every_cube_matters(env: ManipulationEnv) -> None:
    assert _scene(env, {"cubeB": B, "cubeA": A_ON_B, "cubeC": C_ON_A})
    assert _scene(env, {"cubeB": B, "cubeA": A_ON_B + [0.01, -0.01, 0], "cubeC": C_ON_A + [0.015, 0, 0]})
    # A on B but C on the table beside the tower: only the first stack
    assert not _scene(env, {"cubeB": B, "cubeA": A_ON_B, "cubeC": B + [0, 0.08, -0.005]})
    # C on A, but A on the table beside B (C's centre at 0.86, A's at 0.82)
    a = B + [0.0, -0.08, -0.005]
    assert not _scene(env, {"cubeB": B, "cubeA": a, "cubeC": a + [0, 0, 0.04 - TOUCH]})
    # the order matters: A on C on B is not C on A on B
    c_on_b = B + [0, 0, HALF["cubeB"] + HALF["cubeC"] - TOUCH]
    assert not _scene(env, {"cubeB": B, "cubeC": c_on_b, "cubeA": c_on_b + [0, 0, 0.04 - TOUCH]})
    # C floating 2 cm above A: not touching
    assert not _scene(env, {"cubeB": B, "cubeA": A_ON_B, "cubeC": C_ON_A + [0, 0, 0.02]})


def test_c_must_be_above_z_088(env: ManipulationEnv) -> None:
    """MimicGen's `_check_cubeC_lifted` margin: C's centre more than 0.08 m above the table, C touching A. C
    held beside the tower, touching A's side, its centre just above / just below z 0.88."""
    side = A_ON_B + [2 * HALF["cubeA"] - TOUCH, 0, 0]
    for z, ok in ((0.8805, True), (0.8795, False)):
        assert _scene(env, {"cubeB": B, "cubeA": A_ON_B, "cubeC": side * [1, 1, 0] + [0, 0, z]}) == ok, z


def test_a_must_be_above_z_084(env: ManipulationEnv) -> None:
    """The Stack margin: A's centre more than 0.04 m above the table, A touching B. A beside B touching its side,
    just above / just below z 0.84, with C resting on A by one edge (turned 45 degrees about x, so C's centre
    stays above 0.88 either way and only A's height decides)."""
    tilt = (np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0)
    for z, ok in ((0.8405, True), (0.8395, False)):
        a = np.array([B[0] + HALF["cubeB"] + HALF["cubeA"] - TOUCH, B[1], z])
        c = a + [0, 0, HALF["cubeA"] + HALF["cubeC"] * np.sqrt(2) - TOUCH]
        assert c[2] > 0.88
        assert _scene(env, {"cubeB": B, "cubeA": a, "cubeC": (c, tilt)}) == ok, z
        assert env.contacts_between(env.body_geoms("cubeC"), env.body_geoms("cubeA")), "C should rest on A"


def _grasp(env: ManipulationEnv, body: str) -> None:
    """Bring the hand down over `body` with the fingers across it and close them on it."""
    p = env.object_pose(body)[:3, 3]
    for target, g, n in ((p + [0, 0, 0.08], -1.0, 30), (p + [0, 0, 0.003], -1.0, 30), (p + [0, 0, 0.003], 1.0, 12)):
        for _ in range(n):
            env.step_target(target, R_DOWN, g)
    assert env.is_grasping(body), f"set-up failed: not grasping {body} (eef at {env.eef_pose()[:3, 3]})"


def test_a_held_cube_is_not_stacked(env: ManipulationEnv) -> None:
    """robosuite's not-grasped condition, and the signals generation splits the demos at: C held on top of the
    tower is no success (grasp_2 on), A held on B is not `stack_1` (grasp_1 on)."""
    tower = {"cubeB": B, "cubeA": A_ON_B, "cubeC": C_ON_A}
    assert _scene(env, tower)
    _grasp(env, "cubeC")
    assert not env.is_success()
    assert env.task.subtask_signals(env) == {"grasp_1": False, "stack_1": True, "grasp_2": True}
    _scene(env, {"cubeB": B, "cubeA": A_ON_B, "cubeC": B + [0, 0.1, -0.005]})
    assert env.task.subtask_signals(env) == {"grasp_1": False, "stack_1": True, "grasp_2": False}
    _grasp(env, "cubeA")
    assert env.task.subtask_signals(env) == {"grasp_1": True, "stack_1": False, "grasp_2": False}


# --- reset distribution ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("variant,r", [("D0", 0.10), ("D1", 0.20)])
def test_reset_distribution_over_200_resets(variant: str, r: float) -> None:
    """TASKS.md: every cube uniform in +/-r about the table centre, uniform yaw, resting on the table, footprint
    discs clear of each other (robosuite's rejection rule); success false at every start."""
    env = make_env("stack_three", variant)
    xy = {name: [] for name in HALF}
    yaw = {name: [] for name in HALF}
    tol = 5e-4  # settling moves a cube by well under 0.5 mm
    for seed in range(N_RESETS):
        env.reset(seed=seed)
        assert not env.is_success(), f"seed {seed}: success at the start"
        assert not any(env.task.subtask_signals(env).values()), f"seed {seed}: a signal is on at the start"
        for name in HALF:
            T = env.object_pose(name)
            xy[name].append(T[:2, 3])
            yaw[name].append(np.arctan2(T[1, 0], T[0, 0]))
            assert T[2, 3] == pytest.approx(TABLE_Z + HALF[name], abs=tol), f"{name} not resting on the table"
            assert T[2, 2] > 1 - 1e-4, f"{name} not flat on the table"
        for i, a in enumerate(HALF):
            for b in list(HALF)[i + 1:]:
                gap = np.linalg.norm(xy[a][-1] - xy[b][-1])
                assert gap > RADIUS[a] + RADIUS[b] - tol, f"seed {seed}: {a} and {b} overlap ({gap:.4f} m)"
    for name in HALF:
        p = np.stack(xy[name])
        assert p.min() >= -r - tol and p.max() <= r + tol, f"{name} outside +/-{r} m"
        for k in range(2):  # uniform over the range: 200 draws leave no more than ~5% unvisited at either end
            assert p[:, k].min() < -0.9 * r and p[:, k].max() > 0.9 * r, (name, k)
            # a uniform draw's mean is 0 and its standard deviation r / sqrt(3); the rejection rule shifts the
            # later cubes' densities a little towards the edges, far less than these bounds
            assert abs(p[:, k].mean()) < 0.15 * r and 0.85 < p[:, k].std() / (r / np.sqrt(3)) < 1.15, (name, k)
        angles = np.mod(yaw[name], 2 * np.pi)  # uniform in [0, 2 pi): every quarter visited often
        assert np.histogram(angles, bins=4, range=(0, 2 * np.pi))[0].min() > 0.15 * N_RESETS, name


def test_task_declares_mimicgens_decomposition() -> None:
    t = StackThree()
    assert t.variants == ("D0", "D1") and t.horizon == 400 and t.objects == ("cubeA", "cubeB", "cubeC")
    assert [(s.object_ref, s.term_signal, s.term_offset_range) for s in t.subtasks] == [
        ("cubeA", "grasp_1", (10, 20)), ("cubeB", "stack_1", (10, 20)), ("cubeC", "grasp_2", (10, 20)),
        ("cubeA", None, (0, 0))]
    assert [s.holds for s in t.subtasks] == [None, "cubeA", None, "cubeC"]
    env = make_env("stack_three", "D0")
    for name, half in HALF.items():
        np.testing.assert_allclose(env.model.geom(f"{name}_g").size, [half] * 3)
        assert env.model.body(name).mass[0] == pytest.approx(1000 * (2 * half) ** 3)  # density 1000
        np.testing.assert_allclose(env.model.geom(f"{name}_g").friction, [1, 0.005, 0.0001])


# --- demonstrator and generation ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RecordStats]:
    path = tmp_path_factory.mktemp("stack_three") / "source.hdf5"
    return path, record_source_demos("stack_three", "D0", NUM_SOURCES, path, seed=0, progress=False)


def test_demonstrator_solves_seeded_d0_episodes(source: tuple[Path, RecordStats]) -> None:
    """Every seeded attempt succeeds, and each demo raises the signals in MimicGen's order (grasp A, A on B,
    grasp C) before the final success, within the 400-step horizon."""
    path, stats = source
    assert stats.num_demos == NUM_SOURCES and stats.num_attempts == NUM_SOURCES, stats
    with h5py.File(path, "r") as f:
        for name, demo in f["data"].items():
            signals = demo["datagen_info/subtask_term_signals"]
            first = [int(np.argmax(signals[s][()] > 0)) for s in ("grasp_1", "stack_1", "grasp_2")]
            assert all(signals[s][()].any() for s in ("grasp_1", "stack_1", "grasp_2")), name
            rewards = demo["rewards"][()]
            assert first[0] < first[1] < first[2] < int(np.argmax(rewards > 0)), (name, first)
            assert len(rewards) <= 400


def test_generated_demos_replay_to_success(source: tuple[Path, RecordStats], tmp_path: Path) -> None:
    """A few D1 demos generated with the transform adapter: each, replayed action by action from its recorded
    start state, reaches the task's success."""
    out = tmp_path / "gen"
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        stats = run_generation(GenerateConfig(task=TaskConfig("stack_three", "D1"), source=str(source[0]),
                                              num_demos=3, max_attempts=30, out=str(out), progress=False,
                                              physical_validity=False))
    finally:
        torch.set_num_threads(threads)
    assert stats["num_success"] == 3
    env = make_env("stack_three", "D1")
    with h5py.File(out / "demo.hdf5", "r") as f:
        assert len(f["data"]) == 3
        for name, demo in f["data"].items():
            env.reset_to(demo["states"][0])
            np.testing.assert_array_equal(env.get_state(), demo["states"][0])
            success = [env.act(a) for a in demo["actions"][()]]
            assert any(success), f"{name} does not reach success on replay"
