"""Threading (mgtorch/envs/tasks/threading.py, its MJCF and its demonstrator) against MimicGen's task
(../shared TASKS.md section 7): the compiled geometry, a hole that only a shaft lined up with it gets through,
the success check on hand-built states just inside and just outside its threshold, the reset distributions over
200 resets per variant, the demonstrator on D0, and generated demos that replay to success.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import record_source_demos, run_actions
from mgtorch.demos.scripted import get_script
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.factory import make_env
from mgtorch.envs.tasks.threading import RING_CENTRE, SHAFT_CENTRE
from mgtorch.geometry_np import rotation_about_z, transform_points

N_RESETS = 200
SETTLE_TOL = 5e-4  # m: objects shift this much at most while settling on the table during reset
DEG = np.pi / 180
RANGES = {  # variant -> object -> (x, y, yaw [rad]) ranges about the table centre (TASKS.md section 7)
    "D0": {"needle": ((-0.2, -0.05), (0.15, 0.25), (-120 * DEG, -60 * DEG)),
           "tripod": ((0.0, 0.0), (-0.15, -0.15), (90 * DEG, 90 * DEG))},
    "D1": {"needle": ((-0.2, 0.05), (0.15, 0.25), (-210 * DEG, 30 * DEG)),
           "tripod": ((-0.1, 0.15), (-0.2, -0.1), (30 * DEG, 150 * DEG))},
    "D2": {"needle": ((-0.2, 0.05), (-0.25, -0.15), (-210 * DEG, 30 * DEG)),
           "tripod": ((-0.1, 0.15), (0.1, 0.2), (-150 * DEG, -30 * DEG))},
}
NEEDLE_R, TRIPOD_R = np.hypot(0.02, 0.08), np.hypot(0.05, 0.05)  # robosuite's placement radii


def _free_qpos(env: ManipulationEnv, body: str) -> tuple[int, int]:
    j = env.model.body(body).jntadr[0]
    assert env.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    return int(env.model.jnt_qposadr[j]), int(env.model.jnt_dofadr[j])


def _place_needle(env: ManipulationEnv, shaft_centre: np.ndarray, tip_dir: np.ndarray) -> None:
    """Put the needle, level, with its shaft's centre at `shaft_centre` and its tip pointing along the horizontal
    `tip_dir` (the needle's -y); zero its velocity."""
    yaw = np.arctan2(tip_dir[0], -tip_dir[1])  # the yaw whose -y axis is tip_dir
    a, v = _free_qpos(env, "needle")
    env.data.qpos[a:a + 3] = shaft_centre - rotation_about_z(yaw) @ SHAFT_CENTRE
    env.data.qpos[a + 3:a + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    env.data.qvel[v:v + 6] = 0.0


def _ring_frame(env: ManipulationEnv) -> tuple[np.ndarray, np.ndarray]:
    """World ring centre [3] and the hole's axis [3] (the tripod's x)."""
    T = env.object_pose("tripod")
    return transform_points(T, RING_CENTRE), T[:3, 0].copy()


@pytest.fixture(scope="module")
def env() -> ManipulationEnv:
    return make_env("threading", "D0")


# --- the scene ------------------------------------------------------------------------------------------------
def test_geometry_masses_and_contact_parameters_are_mimicgens(env: ManipulationEnv) -> None:
    m = env.model
    assert m.body("needle").mass[0] == pytest.approx(0.0076, abs=1e-4)
    assert m.body("tripod").mass[0] == pytest.approx(0.0181, abs=2e-4)
    np.testing.assert_allclose(m.geom("needle_shaft").size, [0.005, 0.06, 0.005])  # 0.01 x 0.12 x 0.01
    np.testing.assert_allclose(m.geom("needle_handle").size, [0.02, 0.02, 0.02])
    ring = [m.geom(f"tripod_ring_{i}") for i in range(20)]
    pos = np.stack([g.pos for g in ring])  # geom centres in the tripod frame
    np.testing.assert_allclose(pos.mean(axis=0), RING_CENTRE, atol=1e-12)
    rel, half = np.abs(pos - RING_CENTRE), np.array([g.size for g in ring])
    outer = (rel[:, 1:] + half[:, 1:]).max(axis=0) * 2
    # the hole: the largest square about the centre (in the y-z plane) that no ring box reaches into
    inner = np.min(np.maximum(rel[:, 1] - half[:, 1], rel[:, 2] - half[:, 2])) * 2
    np.testing.assert_allclose(outer, [0.024, 0.024], atol=1e-12)
    assert inner == pytest.approx(0.016)
    assert 2 * half[:, 0].max() == pytest.approx(0.01)  # 1 cm thick along the hole's axis, the tripod's x
    for g in ("needle_shaft", *(f"tripod_ring_{i}" for i in range(20))):
        np.testing.assert_allclose(m.geom(g).friction, [0.3, 0.005, 0.0001], err_msg=g)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] in (m.body("needle").id, m.body("tripod").id):
            assert m.geom_contype[g] and m.geom_conaffinity[g], f"{m.geom(g).name} collides with nothing"
            np.testing.assert_allclose(m.geom_solref[g], [0.02, 1.0])
    for body in ("needle", "tripod"):
        _, v = _free_qpos(env, body)
        assert m.dof_damping[v] == pytest.approx(0.0005)
    # nothing holds the objects but contact: no equality constraint and no contact exclusion names them
    objects = {m.body("needle").id, m.body("tripod").id}
    assert not any({m.eq_obj1id[i], m.eq_obj2id[i]} & objects for i in range(m.neq)
                   if m.eq_type[i] != mujoco.mjtEq.mjEQ_JOINT)
    assert not any({m.exclude_signature[i] >> 16, m.exclude_signature[i] & 0xFFFF} & objects for i in range(m.nexclude))


def test_robot_and_table_as_robosuite_places_them(env: ManipulationEnv) -> None:
    np.testing.assert_allclose(env.model.body("link0").pos, [-0.56, 0.0, 0.912])
    table = env.model.geom("table")
    np.testing.assert_allclose(table.size, [0.4, 0.4, 0.025])
    assert table.pos[2] + table.size[2] == pytest.approx(env.task.table_z) == pytest.approx(0.8)


@pytest.mark.parametrize("offset,passes", [(0.0, True), (0.002, True), (0.006, False), (-0.006, False)])
def test_only_a_shaft_lined_up_with_the_hole_gets_through(offset: float, passes: bool) -> None:
    """A free needle flying along the hole's axis (gravity off, robot far away), its shaft's centre line `offset`
    m above the axis: within the 3 mm clearance it passes and the success check fires; 6 mm off, the shaft hits
    the ring's boxes, which stop it (and push the light tripod), so the shaft never reaches the ring's centre."""
    env = make_env("threading", "D0")
    env.reset(seed=0)
    m, d = env.model, env.data
    m.opt.gravity[:] = 0.0
    ring, axis = _ring_frame(env)
    tip_dir = -axis  # D0's needle comes from +y, the tripod's x at a yaw of 90 degrees
    _place_needle(env, ring - 0.1 * tip_dir + [0.0, 0.0, offset], tip_dir)
    _, v = _free_qpos(env, "needle")
    d.qvel[v:v + 3] = 0.2 * tip_dir
    mujoco.mj_forward(m, d)
    assert not env.is_success()
    shaft, ring_geoms = m.geom("needle_shaft").id, {m.geom(f"tripod_ring_{i}").id for i in range(20)}
    reached = touched = False
    for _ in range(400):  # 0.8 s: at 0.2 m/s the shaft's centre passes the ring's after 0.5 s
        mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
        reached |= env.is_success()
        touched |= any((c.geom1 == shaft and c.geom2 in ring_geoms) or (c.geom2 == shaft and c.geom1 in ring_geoms)
                       for c in d.contact[:d.ncon])
    assert reached == passes
    assert touched != passes, "the shaft must touch the ring exactly when it misses the hole"


# --- success --------------------------------------------------------------------------------------------------
def _success_with_shaft_at(env: ManipulationEnv, offset_axial: float, offset_up: float = 0.0) -> bool:
    ring, axis = _ring_frame(env)
    _place_needle(env, ring + offset_axial * axis + [0.0, 0.0, offset_up], -axis)
    mujoco.mj_forward(env.model, env.data)
    return env.is_success()


@pytest.mark.parametrize("variant", ["D0", "D1", "D2"])
def test_success_predicate_on_hand_built_states(variant: str) -> None:
    """MimicGen's check: the shaft geom's centre less than 0.012 m (the ring's half-height) from the ring's
    centre, the mean of its 20 geoms' centres; the gripper need not let go."""
    env = make_env("threading", variant)
    env.reset(seed=3)
    assert _success_with_shaft_at(env, 0.0)
    for axial in (0.0115, -0.0115):
        assert _success_with_shaft_at(env, axial), f"shaft {axial} m along the axis is threaded"
    for axial in (0.0125, -0.0125, 0.05):
        assert not _success_with_shaft_at(env, axial), f"shaft {axial} m along the axis is not"
    up = 0.0025  # inside the hole's 3 mm clearance: the check is a 3-D distance
    assert _success_with_shaft_at(env, np.sqrt(0.0118**2 - up**2), up)
    assert not _success_with_shaft_at(env, np.sqrt(0.0122**2 - up**2), up)
    # the needle lying on the table far from the ring
    a, _ = _free_qpos(env, "needle")
    env.data.qpos[a:a + 3] = (-0.1, 0.2, 0.82)
    mujoco.mj_forward(env.model, env.data)
    assert not env.is_success()


# --- resets -----------------------------------------------------------------------------------------------------
def _yaw(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


@pytest.mark.parametrize("variant", ["D0", "D1", "D2"])
def test_reset_distribution_matches_mimicgens(variant: str) -> None:
    """Over 200 resets: positions and yaws inside the variant's ranges and spread over them (200 uniform draws
    leave under 5% of a range unvisited at either end), the tripod clear of the needle's placement disc, both
    objects resting upright on the table, no subtask done and no success."""
    env = make_env("threading", variant)
    seen: dict[str, list[tuple[float, float, float]]] = {"needle": [], "tripod": []}
    for seed in range(N_RESETS):
        env.reset(seed=seed)
        for name in seen:
            T = env.object_pose(name)
            seen[name].append((T[0, 3], T[1, 3], _yaw(T)))
            assert T[2, 2] > np.cos(0.01), f"seed {seed}: {name} not upright"  # within 0.6 degrees
        assert env.object_pose("needle")[2, 3] == pytest.approx(0.82, abs=1e-3)
        assert env.object_pose("tripod")[2, 3] == pytest.approx(0.896, abs=1e-3)
        assert np.linalg.norm(env.object_pose("needle")[:2, 3] - env.object_pose("tripod")[:2, 3]) > NEEDLE_R + TRIPOD_R
        assert not env.is_success(), f"seed {seed}: solved at reset"
        assert not any(env.datagen_info()["subtask_term_signals"].values())
    for name, ranges in RANGES[variant].items():
        values = np.array(seen[name])
        for k, (lo, hi) in enumerate(ranges):
            x = values[:, k]
            tol = SETTLE_TOL if k < 2 else 1e-3
            if k == 2:  # yaw: measured from the range's start, modulo a full turn
                x, hi, lo = np.mod(x - lo + tol, 2 * np.pi) - tol, hi - lo, 0.0
            assert x.min() >= lo - tol and x.max() <= hi + tol, f"{name} axis {k} outside {lo, hi}"
            if hi > lo:
                width = hi - lo
                assert x.min() < lo + 0.05 * width and x.max() > hi - 0.05 * width, f"{name} axis {k} not spread"


# --- demonstrator and generation ------------------------------------------------------------------------------
def test_demonstrator_threads_the_needle_on_d0(env: ManipulationEnv) -> None:
    script = get_script("threading")
    for seed in range(3):
        env.reset(seed=seed)
        tripod = env.object_pose("tripod")[:3, 3]
        rec, ok = run_actions(env, script(env, np.random.default_rng([0, seed, 1])), env.task.horizon)
        assert ok, f"seed {seed}: not threaded in {len(rec)} steps"
        assert rec.datagen_info()["subtask_term_signals/grasp"].max() == 1.0, "the needle was never grasped"
        assert np.linalg.norm(env.object_pose("tripod")[:3, 3] - tripod) < 0.002, "the tripod was pushed"


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """demo.hdf5 of a 3-demo D0 generation (transform) from 3 scripted source demos."""
    root = tmp_path_factory.mktemp("threading")
    record_source_demos("threading", "D0", 3, root / "source.hdf5", seed=0, progress=False)
    cfg = GenerateConfig(task=TaskConfig("threading", "D0"), source=str(root / "source.hdf5"), num_demos=3,
                         max_attempts=15, out=str(root / "gen"), progress=False, physical_validity=False)
    stats = run_generation(cfg)
    assert stats["num_success"] == 3
    return root / "gen" / "demo.hdf5"


def test_generated_demos_replay_to_success(generated: Path) -> None:
    env = make_env("threading", "D0")
    with h5py.File(generated, "r") as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        assert len(names) == 3
        for name in names:
            g = f["data"][name]
            env.reset_to(g["initial_state"][()])
            success = [env.step(a)[2] for a in g["actions"][()]]
            assert any(success), f"{name} does not thread the needle on replay"
