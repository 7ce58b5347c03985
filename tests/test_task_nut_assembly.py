"""NutAssembly (mgtorch/envs/tasks/nut_assembly.py) against robosuite's NutAssembly / MimicGen's NutAssembly_D0
(../shared TASKS.md section 13): the round nut's geometry, insertion as a contact problem, the success predicate
and subtask signals on hand-built states, the reset distribution over 200 resets, the scripted demonstrator, and
generated demos that replay to success."""

from __future__ import annotations

from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import RecordStats, record_source_demos, run_actions
from mgtorch.demos.scripted import get_script
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.factory import make_env
from tests.layouts import place_body

TABLE_Z = 0.82
PEGS = {"peg": (0.23, 0.10), "round_peg": (0.23, -0.10)}
NUT_PEG = {"nut": "peg", "round_nut": "round_peg"}
RANGES = {"nut": ((-0.115, -0.11), (0.11, 0.225)), "round_nut": ((-0.115, -0.11), (-0.225, -0.11))}
SETTLE_TOL = 5e-4  # m: a nut may shift this much while settling on the table during reset
NUM_SOURCES = 3


@pytest.fixture(scope="module")
def env() -> ManipulationEnv:
    return make_env("nut_assembly", "D0")



def _peg(env: ManipulationEnv, peg: str) -> np.ndarray:
    return env.object_pose(peg)[:3, 3]


# --- the scene ------------------------------------------------------------------------------------------------
def test_round_nut_is_robosuites(env: ManipulationEnv) -> None:
    """Eight 0.0225 x 0.045 x 0.02 m walls 0.04245 m from the axis (inner opening 0.0312 m against the round
    peg's 0.02 m), a 0.0505 x 0.03175 m handle at x 0.06, 19.4 g, robosuite's nut contact and damping."""
    m = env.model
    walls = [m.geom(f"round_nut_wall_{k}") for k in range(8)]
    for k, w in enumerate(walls):
        np.testing.assert_allclose(w.size, [0.01125, 0.0225, 0.01])
        r = np.hypot(*w.pos[:2])
        assert r == pytest.approx(0.04245, abs=5e-5)
        # the wall's local x (its thickness) points along the radius: the ring's inner face is 0.0312 m out
        axis = np.zeros(3)
        mujoco.mju_rotVecQuat(axis, np.array([1.0, 0.0, 0.0]), w.quat)
        assert abs(axis[:2] @ (w.pos[:2] / r)) == pytest.approx(1.0, abs=1e-5), f"wall {k} is not radial"
        assert r - w.size[0] == pytest.approx(0.0312, abs=1e-4)
        np.testing.assert_allclose(w.friction, [0.95, 0.3, 0.1])
        np.testing.assert_allclose(w.solref, [0.02, 1.0])
        np.testing.assert_allclose(w.solimp[:3], [0.998, 0.998, 0.001])
        assert w.condim == 4
    angles = np.sort(np.mod([np.arctan2(w.pos[1], w.pos[0]) for w in walls], 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), np.pi / 4, atol=1e-6)  # evenly around the ring
    handle = m.geom("round_nut_handle")
    np.testing.assert_allclose(handle.size, [0.02525, 0.015875, 0.01])
    np.testing.assert_allclose(handle.pos, [0.06, 0.0, 0.0])
    assert m.body("round_nut").mass[0] == pytest.approx(0.0194, abs=2e-4)
    assert m.body("nut").mass[0] == pytest.approx(0.0158, abs=3e-4)  # Square's nut, shared
    assert m.dof_damping[m.joint("round_nut_joint").dofadr[0]] == pytest.approx(0.0005)
    round_peg = m.geom("round_peg_g")
    assert round_peg.type == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(round_peg.size[:2], [0.02, 0.1])
    env.reset(seed=0)
    for peg, xy in PEGS.items():
        np.testing.assert_allclose(_peg(env, peg), [*xy, 0.85], atol=1e-12)
    assert env.task.table_z == TABLE_Z and env.task.horizon == 500


@pytest.mark.parametrize("nut", list(NUT_PEG))
def test_a_nut_goes_down_its_peg_only_when_lined_up(env: ManipulationEnv, nut: str) -> None:
    """Dropped from above the peg's top on its axis, a nut slides down the peg to the table; 2 cm off the axis
    (past the 6.75 / 11 mm clearance) it lands on the peg's top and stays there: the fit is a contact problem."""
    for offset, goes_down in ((0.0, True), (0.02, False)):
        env.reset(seed=0)
        peg = _peg(env, NUT_PEG[nut])
        place_body(env, nut, np.array([peg[0] + offset, peg[1], 0.975]), np.pi)
        mujoco.mj_forward(env.model, env.data)
        T = env.eef_pose()
        for _ in range(40):  # 2 s, the hand still far away
            env.act_target(T[:3, 3], T[:3, :3], -1.0)
        z = env.object_pose(nut)[2, 3]
        if goes_down:
            assert z == pytest.approx(TABLE_Z + 0.01, abs=2e-3), f"{nut} stopped at z {z:.3f}"
        else:
            assert z > 0.92, f"{nut} 2 cm off the axis went down the peg (z {z:.3f})"
        assert env.task.subtask_signals(env)["insert_square_nut"] == (goes_down and nut == "nut")


# --- success predicate and signals on hand-built states -------------------------------------------------------
def _scene(env: ManipulationEnv, nuts: dict[str, np.ndarray]) -> bool:
    for nut, pos in nuts.items():
        place_body(env, nut, pos)
    mujoco.mj_forward(env.model, env.data)
    return env.is_success()


def _on(env: ManipulationEnv, nut: str, d: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """A nut's centre on its own peg's axis at rest on the table, moved by d."""
    return np.array([*_peg(env, NUT_PEG[nut])[:2], TABLE_Z + 0.01]) + d


@pytest.mark.parametrize("nut", list(NUT_PEG))
def test_success_needs_both_nuts_on_their_pegs(env: ManipulationEnv, nut: str) -> None:
    """robosuite's on-peg test for each nut (|dx|, |dy| < 0.03 from its peg's axis, below z 0.87), just
    inside and just outside each threshold, with the other nut in place."""
    env.reset(seed=0)
    other = next(n for n in NUT_PEG if n != nut)
    assert _scene(env, {nut: _on(env, nut), other: _on(env, other)}), "both nuts down on their pegs"
    for d, ok in (((0.0295, 0, 0), True), ((0.0305, 0, 0), False), ((-0.0295, 0, 0), True),
                  ((-0.0305, 0, 0), False), ((0, 0.0295, 0), True), ((0, 0.0305, 0), False),
                  ((0, -0.0295, 0), True), ((0, -0.0305, 0), False)):
        assert _scene(env, {nut: _on(env, nut, d), other: _on(env, other)}) == ok, (nut, d)
    z = np.array([0.0, 0.0, 1.0])
    assert _scene(env, {nut: _on(env, nut) + (0.8695 - TABLE_Z - 0.01) * z})
    assert not _scene(env, {nut: _on(env, nut) + (0.8705 - TABLE_Z - 0.01) * z}), "held up on the peg"
    assert not _scene(env, {nut: np.array([-0.11, 0.0, TABLE_Z + 0.01])}), "one nut still on the table"


def test_each_nut_on_its_own_peg(env: ManipulationEnv) -> None:
    """The square nut on the round peg and the round nut on the square peg is no success."""
    env.reset(seed=0)
    assert not _scene(env, {"nut": _on(env, "round_nut"), "round_nut": _on(env, "nut")})


def test_success_and_insert_signal_need_the_gripper_to_let_go(env: ManipulationEnv) -> None:
    """The release check (grip site more than 0.0424 m from each nut's centre) at 0.0415 / 0.0430 m, for the
    success and for `insert_square_nut`; both pegs are moved under the nuts (mocap) for it."""
    env.reset(seed=0)
    R_down = np.diag([1.0, -1.0, -1.0])
    for _ in range(60):
        env.step_target(np.array([0.0, 0.0, 0.905]), R_down, -1.0)
    eef = env.eef_pose()[:3, 3]
    for nut in NUT_PEG:
        other = next(n for n in NUT_PEG if n != nut)
        for d, ok in ((0.0415, False), (0.0430, True)):
            env.reset(seed=0)
            for _ in range(60):
                env.step_target(np.array([0.0, 0.0, 0.905]), R_down, -1.0)
            np.testing.assert_allclose(env.eef_pose()[:3, 3], eef, atol=1e-6)
            pos = eef + np.array([np.sqrt(d**2 - 0.04**2), 0.0, -0.04])
            env.data.mocap_pos[env.model.body(NUT_PEG[nut]).mocapid[0]][:2] = pos[:2]
            assert _scene(env, {nut: pos, other: _on(env, other)}) == ok, (nut, d)
            assert env.task.subtask_signals(env)["insert_square_nut"] == (ok or nut != "nut"), (nut, d)


def test_grasp_signals_follow_the_finger_pads(env: ManipulationEnv) -> None:
    """`grasp_square_nut` / `grasp_round_nut` are robosuite's grasp test on each nut: closing the fingers on the
    square nut's handle raises the first only."""
    env.reset(seed=1)
    T = env.object_pose("nut")
    yaw = np.arctan2(T[1, 0], T[0, 0])
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ np.diag([1, -1, -1])
    handle = T[:3, :3] @ np.array([0.064, 0.0, 0.0]) + T[:3, 3] + [0, 0, 0.008]
    for p, grip, n in ((handle + [0, 0, 0.08], -1.0, 40), (handle, -1.0, 40), (handle, 1.0, 12)):
        for _ in range(n):
            env.step_target(p, R, grip)
    signals = env.task.subtask_signals(env)
    assert signals == {"grasp_square_nut": True, "insert_square_nut": False, "grasp_round_nut": False}
    assert not env.is_success()


# --- reset distribution ---------------------------------------------------------------------------------------
def test_reset_distribution_over_200_resets(env: ManipulationEnv) -> None:
    """Each nut inside its published range and spread over it, both yaws uniform, the placement discs
    (r 0.11 m each) apart, both nuts resting on the table, the pegs fixed; no success and no signal at reset."""
    xy: dict[str, list[np.ndarray]] = {nut: [] for nut in RANGES}
    yaws: dict[str, list[float]] = {nut: [] for nut in RANGES}
    for seed in range(200):
        env.reset(seed=seed)
        for nut in RANGES:
            T = env.object_pose(nut)
            xy[nut].append(T[:2, 3])
            yaws[nut].append(np.arctan2(T[1, 0], T[0, 0]))
            assert T[2, 3] == pytest.approx(TABLE_Z + 0.01, abs=1e-3) and T[2, 2] > 0.999, f"{nut} not resting flat"
        for peg, p in PEGS.items():
            np.testing.assert_allclose(_peg(env, peg), [*p, 0.85], atol=1e-12)
        assert np.linalg.norm(xy["nut"][-1] - xy["round_nut"][-1]) > 0.22 - SETTLE_TOL
        assert not env.is_success(), f"solved at reset (seed {seed})"
        assert not any(env.task.subtask_signals(env).values()), f"a subtask is done at reset (seed {seed})"
    for nut, ranges in RANGES.items():
        p = np.stack(xy[nut])
        for k, (lo, hi) in enumerate(ranges):
            assert p[:, k].min() >= lo - SETTLE_TOL and p[:, k].max() <= hi + SETTLE_TOL, (nut, k)
            width = hi - lo  # uniform: 200 draws leave no more than ~5% of the range unvisited at either end
            assert p[:, k].min() < lo + 0.05 * width and p[:, k].max() > hi - 0.05 * width, (nut, k)
            # and fill it evenly: each half holds between 35% and 65% of the draws
            assert 0.35 < np.mean(p[:, k] < (lo + hi) / 2) < 0.65, (nut, k)
        assert np.ptp(np.mod(yaws[nut], 2 * np.pi)) > 1.9 * np.pi, f"{nut}'s yaw is uniform in (0, 2 pi)"


# --- demonstrator and generation ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RecordStats]:
    path = tmp_path_factory.mktemp("nut_assembly") / "source.hdf5"
    return path, record_source_demos("nut_assembly", "D0", NUM_SOURCES, path, seed=0, progress=False)


def test_demonstrator_solves_seeded_d0_scenes_subtask_by_subtask(env: ManipulationEnv,
                                                                 source: tuple[Path, RecordStats]) -> None:
    """The recorder kept every attempt, and in each kept demo the signals rise in MimicGen's order: the square
    nut grasped, then on its peg and released, then the round nut grasped; the demo ends in success."""
    path, stats = source
    assert stats.num_attempts == NUM_SOURCES and stats.num_problematic == 0
    with h5py.File(path, "r") as f:
        for name in f["data"]:
            g = f["data"][name]
            sig = g["datagen_info"]["subtask_term_signals"]
            firsts = [int(np.argmax(sig[k][()] > 0)) for k in ("grasp_square_nut", "insert_square_nut",
                                                                 "grasp_round_nut")]
            assert all(sig[k][()].any() for k in sig), name
            assert firsts == sorted(firsts) and len(set(firsts)) == 3, (name, firsts)
            assert g["rewards"][-1] == 1.0
    for seed in (40, 41):  # other scenes, other variation
        env.reset(seed=seed)
        _, ok = run_actions(env, get_script("nut_assembly")(env, np.random.default_rng(seed)), env.task.horizon)
        assert ok, f"the demonstrator failed on seed {seed}"


def test_generated_demos_replay_to_success(source: tuple[Path, RecordStats],
                                           tmp_path_factory: pytest.TempPathFactory) -> None:
    """A short transform generation: every kept demo's actions, replayed from its recorded initial state,
    reproduce its states and reach success."""
    out = tmp_path_factory.mktemp("nut_assembly_gen") / "run"
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        stats = run_generation(GenerateConfig(task=TaskConfig("nut_assembly", "D0"), source=str(source[0]),
                                              num_source_demos=NUM_SOURCES, num_demos=2, out=str(out),
                                              progress=False, physical_validity=False))
    finally:
        torch.set_num_threads(threads)
    assert stats["num_success"] == 2
    env = make_env("nut_assembly", "D0")
    with h5py.File(out / "demo.hdf5", "r") as f:
        assert len(f["data"]) == 2
        for name in f["data"]:
            g = f["data"][name]
            env.reset_to(g["initial_state"][()])
            states, success = g["states"][()], False
            for t, action in enumerate(g["actions"][()]):
                np.testing.assert_array_equal(env.get_state(), states[t], err_msg=f"{name} step {t}")
                success = env.act(action) or success
            assert success, f"{name} does not replay to success"
