"""ThreePieceAssembly (mgtorch/envs/tasks/three_piece_assembly.py) against MimicGen's task (../shared TASKS.md).

The compiled model's pieces (dimensions, clearances, masses, contact); the success predicate and the `insert_1`
signal on hand-built states just inside and just outside each threshold, and with a piece held by the pads; the
reset distributions over 200 resets per variant; the demonstrator on seeded D0 episodes; and a short generation
whose demos replay from their recorded start states to success.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mgtorch.data.robomimic_reader import read_dataset
from mgtorch.datagen.config import DatagenConfig, GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import record_source_demos, run_actions
from mgtorch.demos.scripted import get_script
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.factory import make_env
from mgtorch.envs.tasks.stack import place_free_body
from mgtorch.geometry_np import heading

TASK = "three_piece_assembly"
TABLE_Z = 0.8
R_DOWN = np.diag([1.0, -1.0, -1.0])
N_RESETS = 200
SETTLE_TOL = 5e-4  # m: the pieces settle onto the table by well under 0.5 mm during reset


@pytest.fixture(scope="module")
def env() -> ManipulationEnv:
    return make_env(TASK, "D0")


# --- the scene ------------------------------------------------------------------------------------------------
def _extent(m: mujoco.MjModel, body: str, axis: int) -> tuple[float, float]:
    """The body's collision geoms' span along one of its own axes (all its geoms are axis-aligned boxes)."""
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(body).id]
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in geoms)
    return (min(m.geom_pos[g][axis] - m.geom_size[g][axis] for g in geoms),
            max(m.geom_pos[g][axis] + m.geom_size[g][axis] for g in geoms))


def test_pieces_are_mimicgens(env: ManipulationEnv) -> None:
    """Bounding boxes centred on the body frames, the hole, ridge and slot clearances, masses and contact."""
    m = env.model
    boxes = {"base": (0.19, 0.19, 0.038), "piece_1": (0.102, 0.102, 0.102), "piece_2": (0.12, 0.12, 0.16)}
    for body, size in boxes.items():
        for axis in range(3):
            lo, hi = _extent(m, body, axis)
            assert (lo, hi) == pytest.approx((-size[axis] / 2, size[axis] / 2), abs=1e-12), (body, axis)
        assert m.jnt_type[m.body(body).jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE
        assert m.dof_damping[m.jnt_dofadr[m.body(body).jntadr[0]]] == pytest.approx(0.0005)
    # the base's hole: the inner faces of its walls
    hole = m.geom("base_wall_px").pos[0] - m.geom("base_wall_px").size[0]
    assert 2 * hole == pytest.approx(0.114)
    plate, ridge = m.geom("piece_1_plate"), m.geom("piece_1_ridge")
    assert 2 * plate.size[:2] == pytest.approx([0.102, 0.102]) and 2 * plate.size[2] == pytest.approx(0.034)
    assert hole - plate.size[0] == pytest.approx(0.006)  # 6 mm of clearance per side in the hole
    assert 2 * ridge.size == pytest.approx([0.034, 0.102, 0.068]) and ridge.pos[0] == 0.0
    wall = m.geom("piece_2_wall_px")
    slot = wall.pos[0] - wall.size[0]
    assert 2 * slot == pytest.approx(0.04) and 2 * wall.size[2] == pytest.approx(0.08)
    assert slot - ridge.size[0] == pytest.approx(0.003)  # 3 mm per side over the ridge
    np.testing.assert_allclose(2 * m.geom("piece_2_knob").size, [0.04, 0.04, 0.04])
    masses = {"base": 8.78, "piece_1": 0.059, "piece_2": 0.141}  # MimicGen's compiled masses
    for body, mass in masses.items():
        assert m.body(body).mass[0] == pytest.approx(mass, rel=0.01), body
    for g in range(m.ngeom):
        if m.body(int(m.geom_bodyid[g])).name in boxes:
            np.testing.assert_allclose(m.geom_solref[g], [0.02, 1.0])
            np.testing.assert_allclose(m.geom_solimp[g][:3], [0.9, 0.95, 0.001])
            np.testing.assert_allclose(m.geom_friction[g], [1.0, 0.005, 0.0001])
            assert m.geom_contype[g] and m.geom_conaffinity[g], "every piece collides: no trivial insertion"
    for i in range(m.neq):  # the only equality constraint couples the fingers: nothing attaches a piece
        assert m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT
        assert {m.joint(int(m.eq_obj1id[i])).name, m.joint(int(m.eq_obj2id[i])).name} == {"finger_joint1",
                                                                                         "finger_joint2"}


# --- the success predicate ------------------------------------------------------------------------------------
BASE_XY = np.array([0.05, -0.04])  # where the hand-built assemblies stand, well clear of the hand at home


def _assembled(env: ManipulationEnv, d1: np.ndarray | None = None, d2: np.ndarray | None = None) -> bool:
    """The base resting on the table at BASE_XY, piece 1 resting in its hole, piece 2 resting over the ridge,
    each shifted by d [3] from there (piece 2 relative to piece 1). Success after mj_forward."""
    d1 = np.zeros(3) if d1 is None else d1
    d2 = np.zeros(3) if d2 is None else d2
    base_xy, base_z = BASE_XY, TABLE_Z + 0.019
    p1 = np.array([*base_xy, TABLE_Z + 0.051]) + d1
    p2 = np.array([p1[0], p1[1], base_z + 0.099]) + d2
    place_free_body(env, "base", base_xy, base_z, 0.0)
    place_free_body(env, "piece_1", p1[:2], p1[2], np.pi / 2)
    place_free_body(env, "piece_2", p2[:2], p2[2], np.pi / 2)
    mujoco.mj_forward(env.model, env.data)
    return env.is_success()


def test_success_predicate_at_each_threshold(env: ManipulationEnv) -> None:
    """MimicGen's checks: |p1 - base|_xy < 0.02, |p2 - p1|_xy < 0.02, |p2.z - (base.z + 0.08)| < 0.02."""
    env.reset(seed=0)
    assert np.linalg.norm(env.eef_pose()[:3, 3] - [0.05, -0.04, 0.9]) > 0.1, "the hand should be clear"
    assert _assembled(env), "piece 2 resting on the assembly is a success"
    assert env.task.subtask_signals(env)["insert_1"]
    for d, ok in ((0.0195, True), (0.0205, False)):
        for direction in (np.array([1.0, 0.0, 0.0]), np.array([0.6, -0.8, 0.0])):
            # piece 2 goes along with piece 1, so only piece 1's own check changes
            assert _assembled(env, d1=d * direction) == ok, ("piece 1 off the base's centre", d, direction)
            assert env.task.subtask_signals(env)["insert_1"] == ok
            assert _assembled(env, d2=d * direction) == ok, ("piece 2 beside piece 1", d, direction)
    # piece 2's height about base z + 0.08 (it rests at + 0.099: the walls stand on the frame's rims)
    for dz, ok in ((0.0195, True), (0.0205, False), (-0.0195, True), (-0.0205, False)):
        assert _assembled(env, d2=np.array([0.0, 0.0, 0.08 + dz - 0.099])) == ok, dz
    # piece 2 standing on top of the ridge (walls on its top face, 0.102 m above the table) instead of over it
    ridge_top = TABLE_Z + 0.051 + env.model.geom("piece_1_ridge").pos[2] + env.model.geom("piece_1_ridge").size[2]
    assert ridge_top == pytest.approx(0.902)
    assert not _assembled(env, d2=np.array([0.0, 0.0, ridge_top + 0.08 - (TABLE_Z + 0.019 + 0.099)]))
    assert env.object_pose("piece_2")[2, 3] - env.object_pose("base")[2, 3] == pytest.approx(0.163)
    # piece 2 on the assembly while piece 1 sits beside the base (in x-y): no success
    assert not _assembled(env, d1=np.array([0.15, 0.0, 0.0]))


def _grasp(env: ManipulationEnv, grip: np.ndarray, body: str) -> None:
    """Bring the hand down over `grip` [3], fingers along world y, and close them on the piece."""
    for p, g, n in ((grip + [0, 0, 0.08], -1.0, 40), (grip, -1.0, 30), (grip, 1.0, 12)):
        for _ in range(n):
            env.step_target(p, R_DOWN, g)
    assert env.is_grasping(body), f"set-up failed: not grasping {body} (eef at {env.eef_pose()[:3, 3]})"


def test_success_needs_both_pieces_let_go(env: ManipulationEnv) -> None:
    """The assembly held by the pads (piece 2's knob, or piece 1's ridge) is not yet a success, nor is piece 1
    inserted while it is held (`insert_1`), and the grasp signals say which piece the pads hold."""
    env.reset(seed=0)
    assert _assembled(env)
    knob = env.object_pose("piece_2")[:3, 3] + [0, 0, 0.055]
    _grasp(env, knob, "piece_2")
    assert not env.is_success()
    signals = env.task.subtask_signals(env)
    assert signals["grasp_2"] and not signals["grasp_1"] and signals["insert_1"]
    env.reset(seed=0)
    _assembled(env)
    place_free_body(env, "piece_2", np.array([-0.2, 0.2]), TABLE_Z + 0.08, np.pi / 2)  # out of the way
    mujoco.mj_forward(env.model, env.data)
    _grasp(env, env.object_pose("piece_1")[:3, 3] + [0, 0, 0.025], "piece_1")
    signals = env.task.subtask_signals(env)
    assert signals["grasp_1"] and not signals["insert_1"] and not signals["grasp_2"]
    for _ in range(8):  # let go: piece 1 stays in the hole and counts as inserted
        env.step_target(env.last_target[:3, 3], R_DOWN, -1.0)
    assert env.task.subtask_signals(env)["insert_1"] and not env.task.subtask_signals(env)["grasp_1"]


# --- reset distributions ----------------------------------------------------------------------------------------
RANGES = {  # variant -> base (x, y) range (None: at the origin), base yaw range, the pieces' xy and yaw ranges
    "D0": (None, (0.0, 0.0), (-0.22, 0.22), (1.5708, 1.5708)),
    "D1": ((-0.22, 0.22), (0.0, 0.0), (-0.22, 0.22), (1.5708, 1.5708)),
    "D2": ((-0.22, 0.22), (-np.pi / 4, np.pi / 4), (-0.22, 0.22), (0.0, np.pi)),
}
RADII = {"base": 0.134, "piece_1": 0.072, "piece_2": 0.085}  # robosuite's horizontal radii
REST_Z = {"base": TABLE_Z + 0.019, "piece_1": TABLE_Z + 0.051, "piece_2": TABLE_Z + 0.08}


def _check_range(values: np.ndarray, lo: float, hi: float, what: str, tol: float) -> None:
    assert values.min() >= lo - tol and values.max() <= hi + tol, f"{what} outside {lo, hi}"
    if hi > lo:  # uniform: 200 draws leave no more than ~5% of the range unvisited at either end
        assert values.min() < lo + 0.05 * (hi - lo) and values.max() > hi - 0.05 * (hi - lo), f"{what} not spread"
    else:
        assert np.ptp(values) <= tol, f"{what} should be fixed at {lo}"


@pytest.mark.parametrize("variant", list(RANGES))
def test_reset_distribution(variant: str) -> None:
    """200 resets: every object inside its published range and spread over it, yaws as published, the placement
    discs apart (robosuite's rejection rule), resting upright on the table, nothing done at reset."""
    env = make_env(TASK, variant)
    base_xy, base_yaw, piece_xy, piece_yaw = RANGES[variant]
    pos = {name: [] for name in env.task.objects}
    yaw = {name: [] for name in env.task.objects}
    for seed in range(N_RESETS):
        env.reset(seed=seed)
        for name in env.task.objects:
            T = env.object_pose(name)
            pos[name].append(T[:3, 3])
            yaw[name].append(float(heading(T[:3, :3])))
            assert T[2, 2] > np.cos(0.01), f"seed {seed}: {name} is not upright"
            assert T[2, 3] == pytest.approx(REST_Z[name], abs=1e-3), f"seed {seed}: {name} is not on the table"
        xy = {name: pos[name][-1][:2] for name in pos}
        for a, b in (("base", "piece_1"), ("base", "piece_2"), ("piece_1", "piece_2")):
            assert np.linalg.norm(xy[a] - xy[b]) > RADII[a] + RADII[b] - SETTLE_TOL, f"seed {seed}: {a}, {b}"
        assert not env.is_success(), f"seed {seed}: solved at reset"
        assert not any(env.task.subtask_signals(env).values()), f"seed {seed}: a subtask is done at reset"
    p = {name: np.stack(v) for name, v in pos.items()}
    for k in range(2):
        lo, hi = base_xy or (0.0, 0.0)
        _check_range(p["base"][:, k], lo, hi, f"base axis {k}", SETTLE_TOL)
        for name in ("piece_1", "piece_2"):
            _check_range(p[name][:, k], *piece_xy, f"{name} axis {k}", SETTLE_TOL)
    _check_range(np.array(yaw["base"]), *base_yaw, "base yaw", 1e-3)
    for name in ("piece_1", "piece_2"):  # (0, pi) read as headings in (-pi, pi]: a draw of pi may read -pi
        _check_range(np.mod(np.array(yaw[name]) + 1e-3, 2 * np.pi) - 1e-3, *piece_yaw, f"{name} yaw", 1e-3)


# --- the demonstrator and generation ----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_demonstrator_solves_seeded_d0_episodes(env: ManipulationEnv, seed: int) -> None:
    env.reset(seed=seed)
    rec, ok = run_actions(env, get_script(TASK)(env, np.random.default_rng([0, seed, 1])), env.task.horizon)
    assert ok, f"seed {seed}: no success in {len(rec)} steps"
    info = rec.datagen_info()
    # the subtasks happen in MimicGen's order: grasp piece 1, insert it, grasp piece 2
    first = [int(np.argmax(info[f"subtask_term_signals/{s}"] > 0)) for s in ("grasp_1", "insert_1", "grasp_2")]
    assert 0 < first[0] < first[1] < first[2] < len(rec), first


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three demos generated with the transform adapter from three scripted D0 source demos."""
    root = tmp_path_factory.mktemp(TASK)
    source = root / "source.hdf5"
    record_source_demos(TASK, "D0", 3, source, seed=0, progress=False)
    cfg = GenerateConfig(task=TaskConfig(TASK, "D0"), source=str(source), out=str(root / "gen"), num_demos=3,
                         num_source_demos=3, max_attempts=15, progress=False, physical_validity=False,
                         datagen=DatagenConfig())
    stats = run_generation(cfg)
    assert stats["num_success"] == 3, stats
    return root / "gen" / "demo.hdf5"


def test_generated_demos_replay_to_success(generated: Path) -> None:
    episodes, _, _ = read_dataset(generated)
    assert len(episodes) == 3
    env = make_env(TASK, "D0")
    for ep in episodes:
        env.reset_to(ep.initial_state)
        success = []
        for t, action in enumerate(ep.actions):
            np.testing.assert_array_equal(env.get_state(), ep.states[t], err_msg=f"step {t} differs on replay")
            success.append(env.act(action))
        assert any(success), "a generated demo does not reach success when replayed"
