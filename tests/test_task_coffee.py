"""The Coffee task (mgtorch/envs/tasks/coffee.py) against MimicGen's (../shared TASKS.md section 8): its compiled
geometry, its success predicate on hand-built states, its reset distributions over 200 resets, an insertion that
is decided by contact, its demonstrator, and generated demos that replay to success."""

from __future__ import annotations

from pathlib import Path

import h5py
import mujoco
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import DatagenConfig, GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import record_source_demos
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.factory import make_env
from mgtorch.envs.tasks.coffee import HINGE, hinge_angle

POD_HALF_HEIGHT = 0.0231
SEATED = 0.0475 - 0.0635 + POD_HALF_HEIGHT  # pod centre above the holder's when it rests on the holder floor
N_RESETS = 200
RANGES = {  # variant -> machine (x, y, yaw) ranges, pod (x, y) ranges (TASKS.md section 8)
    "D0": (((0.0, 0.0), (-0.1, -0.1), (-np.pi / 6, -np.pi / 6)), ((-0.13, -0.07), (0.17, 0.23))),
    "D1": (((0.05, 0.15), (-0.2, -0.1), (-np.pi / 6, np.pi / 3)), ((-0.2, 0.05), (0.17, 0.30))),
    "D2": (((-0.05, 0.05), (0.1, 0.2), (2 * np.pi / 3, 7 * np.pi / 6)), ((-0.2, 0.05), (-0.30, -0.17))),
}
SETTLE_TOL = 1e-4  # m: how far the objects move while settling on the table during a reset


def _holder(env: ManipulationEnv) -> tuple[np.ndarray, np.ndarray]:
    b = env.model.body("coffee_pod_holder").id
    return env.data.xpos[b].copy(), env.data.xmat[b].reshape(3, 3).copy()


def _set_pod(env: ManipulationEnv, pos: np.ndarray) -> None:
    m, d = env.model, env.data
    j = m.body("coffee_pod").jntadr[0]
    a, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
    d.qpos[a:a + 3] = pos
    d.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qvel[v:v + 6] = 0.0


def _set_lid(env: ManipulationEnv, angle: float) -> None:
    env.data.qpos[env.model.joint(HINGE).qposadr[0]] = angle


def _success(env: ManipulationEnv, pod: np.ndarray, lid: float = 0.0) -> bool:
    """Success with the pod's centre at `pod` (world) and the hinge at `lid`, after mj_forward."""
    _set_lid(env, lid)
    _set_pod(env, pod)
    mujoco.mj_forward(env.model, env.data)
    return env.is_success()


# --- geometry -----------------------------------------------------------------------------------------------
def test_geometry_is_mimicgens() -> None:
    env = make_env("coffee", "D0")
    m = env.model
    env.reset(seed=0)
    assert m.body("coffee_pod").mass[0] == pytest.approx(0.0066, abs=1e-4)
    assert m.body_subtreemass[m.body("coffee_machine").id] == pytest.approx(6.32, abs=0.01)
    pod = m.geom("coffee_pod_g0")
    lo, hi = m.geom_aabb[pod.id][:3] - m.geom_aabb[pod.id][3:], m.geom_aabb[pod.id][:3] + m.geom_aabb[pod.id][3:]
    np.testing.assert_allclose(hi - lo, [0.0486, 0.0486, 0.0462], atol=1e-6)  # robosuite's bounding box
    np.testing.assert_allclose(pod.pos + (hi + lo) / 2, 0.0, atol=1e-9)  # the body origin is the box's centre
    np.testing.assert_allclose(pod.friction, [1.0, 1.0, 1.0])
    # the holder: 64 wall boxes whose inner faces lie at 0.025 cos(pi/64), outer corners at 0.0295
    holder = m.body("coffee_pod_holder").id
    walls = [g for g in range(m.ngeom) if m.geom_bodyid[g] == holder and m.geom(g).name.startswith("holder_wall")]
    assert len(walls) == 64
    radial = np.array([np.hypot(*m.geom_pos[g][:2]) for g in walls])
    np.testing.assert_allclose(radial - m.geom_size[walls, 0], 0.025 * np.cos(np.pi / 64), atol=1e-6)
    np.testing.assert_allclose(np.hypot(radial + m.geom_size[walls, 0], m.geom_size[walls, 1]), 0.0295, atol=1e-5)
    np.testing.assert_allclose(m.geom_size[walls, 2], 0.028)
    p_holder, _ = _holder(env)
    T_m = env.object_pose("coffee_machine")
    np.testing.assert_allclose(T_m[:3, :3].T @ (p_holder - T_m[:3, 3]), [0.0, 0.1061, 0.0635], atol=1e-4)
    # the lid: hinge about local x at its back edge, 0..120 degrees, damping 0.005; closed 2.8 mm over a seated pod
    hinge = m.joint(HINGE)
    np.testing.assert_allclose(hinge.range, [0.0, 2 * np.pi / 3])
    assert m.dof_damping[hinge.dofadr[0]] == pytest.approx(0.005)
    _set_lid(env, 0.0)
    mujoco.mj_forward(m, env.data)
    lid = env.data.xpos[m.body("coffee_machine_lid").id] - p_holder
    assert lid[2] - 0.0095 - (SEATED + POD_HALF_HEIGHT) == pytest.approx(0.0028, abs=1e-4)
    assert m.jnt_type[m.body("coffee_machine").jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE  # it can be pushed


# --- success predicate -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["D0", "D2"])
def test_success_predicate_thresholds(variant: str) -> None:
    """MimicGen's check just inside and just outside each threshold: the pod's centre within 0.0052 m of the
    holder's axis, its bottom not below the holder's bottom, its top not above the closed lid's underside, and
    the hinge below 15 degrees."""
    env = make_env("coffee", variant)
    env.reset(seed=3)
    h, R = _holder(env)
    seated = h + [0.0, 0.0, SEATED]
    assert _success(env, seated), "the pod on the holder floor under the closed lid"
    assert not _success(env, seated, lid=2 * np.pi / 3), "the lid open"
    for deg, ok in ((14.9, True), (15.1, False)):
        assert _success(env, seated, lid=np.deg2rad(deg)) == ok, f"hinge at {deg} degrees"
    for direction in (R[:, 0], -R[:, 1], np.array([0.6, 0.8, 0.0])):
        for r, ok in ((0.0051, True), (0.0053, False)):
            assert _success(env, seated + r * direction) == ok, f"{r} m off the axis along {direction}"
    bottom = h[2] - 0.028 + POD_HALF_HEIGHT  # pod centre with its bottom at the holder's bottom
    assert _success(env, np.array([h[0], h[1], bottom + 1e-4]))
    assert not _success(env, np.array([h[0], h[1], bottom - 1e-4])), "the pod's bottom below the holder's"
    _set_lid(env, 0.0)
    mujoco.mj_forward(env.model, env.data)
    top = env.data.xpos[env.model.body("coffee_machine_lid").id][2] - 0.0095 - POD_HALF_HEIGHT
    assert _success(env, np.array([h[0], h[1], top - 1e-4]))
    assert not _success(env, np.array([h[0], h[1], top + 1e-4])), "the pod's top above the lid's underside"
    assert not _success(env, np.array([h[0] + 0.2, h[1], 0.8 + POD_HALF_HEIGHT])), "the pod on the table"


# --- reset distributions ------------------------------------------------------------------------------------
def _in_range(value: float, lo: float, hi: float, tol: float) -> bool:
    return lo - tol <= value <= hi + tol


def _free_pose(env: ManipulationEnv, body: str) -> tuple[np.ndarray, float]:
    """A free body's position [3] and yaw about world z, read from qpos (no physics run)."""
    m = env.model
    a = m.jnt_qposadr[m.body(body).jntadr[0]]
    w, z = env.data.qpos[a + 3], env.data.qpos[a + 6]
    return env.data.qpos[a:a + 3].copy(), float(2 * np.arctan2(z, w))


def _check_spread(values: np.ndarray, lo: float, hi: float, tol: float, what: str) -> None:
    assert values.min() >= lo - tol and values.max() <= hi + tol, f"{what} outside {lo, hi}"
    width = hi - lo
    if width > 0:  # uniform: 200 draws leave no more than ~5% of the range unvisited at either end
        assert values.min() < lo + 0.05 * width and values.max() > hi - 0.05 * width, f"{what} not spread"


@pytest.mark.parametrize("variant", list(RANGES))
def test_reset_distribution_matches_mimicgens(variant: str) -> None:
    """200 draws of the task's sampler: machine and pod inside their ranges and spread over them, the pod's yaw
    0, the pod clear of the machine's placement disc, the lid open at 120 degrees, the machine's root 0.1105 m and
    the pod's 0.0231 m above the table. Then 200 resets (the sampler, then 50 physics steps of settling): the pod
    where it was put, nothing grasped, no success. In a few resets (D0, D2) the open fingers start inside the
    machine, which the settling pushes off them (up to ~1 cm): most resets leave the machine where it was drawn."""
    env = make_env("coffee", variant)
    (mx, my, myaw), (px, py) = RANGES[variant]
    drawn: dict[str, list] = {"mx": [], "my": [], "myaw": [], "px": [], "py": []}
    for seed in range(N_RESETS):
        mujoco.mj_resetData(env.model, env.data)
        env.task.sample_scene(env, np.random.default_rng(seed), variant)
        (m_pos, m_yaw), (p_pos, p_yaw) = _free_pose(env, "coffee_machine"), _free_pose(env, "coffee_pod")
        for key, value in zip(drawn, (m_pos[0], m_pos[1], np.mod(m_yaw - myaw[0] + 1e-9, 2 * np.pi) - 1e-9,
                                      p_pos[0], p_pos[1]), strict=True):
            drawn[key].append(value)  # the yaw as an offset from the range's start: the D2 range crosses pi
        assert (m_pos[2], p_pos[2], p_yaw) == pytest.approx((0.9105, 0.8231, 0.0), abs=1e-12)
        assert np.linalg.norm(p_pos[:2] - m_pos[:2]) > 0.158 + 0.0243, "the pod inside the machine's disc"
        assert hinge_angle(env) == pytest.approx(2 * np.pi / 3, abs=1e-12)
    for key, (lo, hi) in zip(drawn, (mx, my, (0.0, myaw[1] - myaw[0]), px, py), strict=True):
        _check_spread(np.array(drawn[key]), lo, hi, 1e-12, key)

    undisturbed = 0
    for seed in range(N_RESETS):
        env.reset(seed=seed)
        T_m, T_p = env.object_pose("coffee_machine"), env.object_pose("coffee_pod")
        assert _in_range(T_p[0, 3], *px, SETTLE_TOL) and _in_range(T_p[1, 3], *py, SETTLE_TOL), f"seed {seed}"
        assert T_p[2, 3] == pytest.approx(0.8231, abs=SETTLE_TOL)
        np.testing.assert_allclose(T_p[:3, :3], np.eye(3), atol=1e-3)  # upright, yaw 0
        near = _in_range(T_m[0, 3], *mx, 0.015) and _in_range(T_m[1, 3], *my, 0.015)
        assert near, f"seed {seed}: machine at {T_m[:2, 3]}"
        undisturbed += _in_range(T_m[0, 3], *mx, SETTLE_TOL) and _in_range(T_m[1, 3], *my, SETTLE_TOL)
        assert hinge_angle(env) > np.deg2rad(100), "the lid starts open"
        assert not env.is_success() and not any(env.task.subtask_signals(env).values()), f"seed {seed}"
    assert undisturbed >= 0.9 * N_RESETS, f"the settling moved the machine in {N_RESETS - undisturbed} resets"


def test_object_observation_layout() -> None:
    env = make_env("coffee", "D1")
    obs = env.reset(seed=1)["object"]
    assert obs.shape == (27,)
    pod, machine = env.object_pose("coffee_pod"), env.object_pose("coffee_machine")
    h, _ = _holder(env)
    eef = env.eef_pose()[:3, 3]
    np.testing.assert_allclose(obs[0:3], pod[:3, 3])
    np.testing.assert_allclose(obs[7:10], eef - pod[:3, 3])
    np.testing.assert_allclose(obs[10:13], machine[:3, 3])
    np.testing.assert_allclose(obs[17:20], h)
    np.testing.assert_allclose(obs[20:23], eef - h)
    np.testing.assert_allclose(obs[23:26], h - pod[:3, 3])
    assert obs[26] == pytest.approx(hinge_angle(env))


# --- the insertion is decided by contact -----------------------------------------------------------------------
def _drop(env: ManipulationEnv, offset: float, lid: float | None = None) -> tuple[np.ndarray, float]:
    """Let the pod go 5 mm above the rim, `offset` m off the holder's axis (the arm held still, away from it),
    then optionally tip the lid to `lid` past upright so it falls; returns the pod's position in the holder frame
    and the hinge angle."""
    env.reset(seed=0)
    h, R = _holder(env)
    _set_pod(env, h + R @ [offset, 0.0, 0.028 + POD_HALF_HEIGHT + 0.005])
    mujoco.mj_forward(env.model, env.data)
    T = env.eef_pose()
    for k in range(70):
        if k == 30 and lid is not None:
            _set_lid(env, lid)
            mujoco.mj_forward(env.model, env.data)
        env.step_target(T[:3, 3], T[:3, :3], -1.0)
    h, R = _holder(env)
    return R.T @ (env.object_pose("coffee_pod")[:3, 3] - h), hinge_angle(env)


def test_pod_falls_in_only_through_the_mouth_and_a_pod_on_the_rim_holds_the_lid_open() -> None:
    """The taper guides a pod released within a few millimetres of the axis down onto the floor; 15 mm off, it
    rests on the rim, and the lid, falling shut from past upright, comes to rest on it (no success)."""
    env = make_env("coffee", "D0")
    seated, angle = _drop(env, 0.005, lid=np.deg2rad(85))
    np.testing.assert_allclose(seated, [0.0, 0.0, SEATED], atol=2e-3)
    assert angle < np.deg2rad(1) and env.is_success(), "the lid falls shut over a seated pod"
    on_rim, angle = _drop(env, 0.015, lid=np.deg2rad(85))
    assert on_rim[2] > 0.028 + 0.01, f"the pod should rest on the rim, it is at {on_rim}"
    assert angle > np.deg2rad(45) and not env.is_success(), "the lid rests on the pod"


# --- demonstrator and generation ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def coffee_source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """Three scripted Coffee D0 source demos (reset seeds 0, 1, 2 when every attempt succeeds)."""
    path = tmp_path_factory.mktemp("coffee") / "src.hdf5"
    stats = record_source_demos("coffee", "D0", 3, path, seed=0, progress=False)
    return path, stats.num_attempts


def _replays_to_success(env: ManipulationEnv, group: h5py.Group) -> bool:
    env.reset_to(group["initial_state"][()])
    states, success = group["states"][()], False
    for t, action in enumerate(group["actions"][()]):
        np.testing.assert_array_equal(env.get_state(), states[t], err_msg=f"step {t}")
        success |= env.step(action)[2]
    return success


def test_demonstrator_succeeds_on_seeded_d0_episodes(coffee_source: tuple[Path, int]) -> None:
    path, attempts = coffee_source
    assert attempts == 3, f"{attempts} attempts for 3 demos"
    env = make_env("coffee", "D0")
    with h5py.File(path, "r") as f:
        for name in f["data"]:
            g = f["data"][name]
            assert _replays_to_success(env, g), name
            grasp = g["datagen_info/subtask_term_signals/grasp"][()]
            assert grasp[0] == 0 and grasp.max() == 1, f"{name}: the pod is never grasped"
            assert hinge_angle(env) < np.deg2rad(1), f"{name}: the lid is not shut"


def test_generated_demos_replay_to_success(coffee_source: tuple[Path, int], tmp_path: Path) -> None:
    """A short transform run (MimicGen's random source selection): every kept demo, replayed from its recorded
    start state, reaches success; the scene it was generated in differs from every source's."""
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        stats = run_generation(GenerateConfig(task=TaskConfig("coffee", "D0"), source=str(coffee_source[0]),
                                              num_demos=2, max_attempts=8, out=str(tmp_path / "run"),
                                              progress=False, physical_validity=False,
                                              datagen=DatagenConfig(selection="random")))
    finally:
        torch.set_num_threads(threads)
    assert stats["num_success"] == 2
    env = make_env("coffee", "D0")
    with h5py.File(tmp_path / "run" / "demo.hdf5", "r") as f, h5py.File(coffee_source[0], "r") as src:
        starts = [src["data"][n]["initial_state"][()] for n in src["data"]]
        assert len(f["data"]) == 2
        for name in f["data"]:
            g = f["data"][name]
            assert all(np.abs(g["initial_state"][()] - s).max() > 1e-3 for s in starts), "a source's own scene"
            assert _replays_to_success(env, g), name
