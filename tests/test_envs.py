"""Checks of the environments (mgtorch/envs/base.py and the registered tasks), walking the task registry.

Every registered task and variant: reproducible resets, documented reset ranges, robomimic observation keys
and shapes, unit (x, y, z, w) quaternions that match the simulator's poses, state round trips and bit-exact
replay, the `datagen_info` record and errors a user can cause (success predicates: tests/test_success_predicates.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from mgtorch import geometry as g
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.factory import make_env
from mgtorch.envs.registry import get_task, task_names
from mgtorch.errors import ConfigError, UnknownNameError
from tests.layouts import OBJECT_OBS

CASES = [(task, variant) for task in task_names() for variant in get_task(task).variants]
IDS = [f"{t}-{v}" for t, v in CASES]
SETTLE_TOL = 5e-4  # m: objects may shift this much while settling on the table during reset

ROBOT_OBS = {  # robomimic low-dim key -> shape
    "robot0_eef_pos": (3,),
    "robot0_eef_quat": (4,),
    "robot0_gripper_qpos": (2,),
    "robot0_joint_pos": (7,),
    "robot0_joint_pos_cos": (7,),
    "robot0_joint_pos_sin": (7,),
    "robot0_joint_vel": (7,),
}


def _in(value: float, lo: float, hi: float, tol: float = SETTLE_TOL) -> bool:
    return lo - tol <= value <= hi + tol


def _yaw(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def check_reset_ranges(env: ManipulationEnv) -> None:
    """The reset distributions of ../shared TASKS.md (MimicGen's D0/D1/D2) documented in mgtorch/envs/tasks/."""
    task, variant = env.task.name, env.variant
    xy = {name: env.object_pose(name)[:2, 3] for name in env.task.objects}
    if task == "stack":
        r = {"D0": 0.08, "D1": 0.20}[variant]
        for name, (x, y) in xy.items():
            assert _in(x, -r, r) and _in(y, -r, r), f"{name} at {(x, y)} outside +/-{r} m ({variant})"
        assert np.linalg.norm(xy["cubeA"] - xy["cubeB"]) > 0.0283 + 0.0354 - SETTLE_TOL, "cubes overlap"
    elif task == "square":
        (nx, ny), (px, py) = xy["nut"], xy["peg"]
        peg_yaw = _yaw(env.object_pose("peg"))
        round_peg = env.data.mocap_pos[env.model.body("round_peg").mocapid[0]][:2]
        if variant in ("D0", "D0_obstacle"):  # D0_obstacle: D0 with the raised round peg on the nut's way
            assert _in(nx, -0.115, -0.11) and _in(ny, 0.11, 0.225), f"nut at {(nx, ny)}"
            np.testing.assert_allclose([px, py], [0.23, 0.10], atol=1e-12)
            np.testing.assert_allclose(round_peg, [0.23, -0.10] if variant == "D0" else [0.07, 0.14], atol=1e-12)
            assert peg_yaw == pytest.approx(0.0, abs=1e-12)
        elif variant == "D1":
            assert _in(nx, -0.115, 0.115) and _in(ny, -0.255, 0.255), f"nut at {(nx, ny)}"
            assert _in(px, -0.1, 0.3, 0) and _in(py, -0.2, 0.2, 0), f"peg at {(px, py)}"
            assert peg_yaw == pytest.approx(0.0, abs=1e-12)
        else:
            assert _in(nx, -0.25, 0.25) and _in(ny, -0.25, 0.25), f"nut at {(nx, ny)}"
            assert _in(px, -0.25, 0.25, 0) and _in(py, -0.25, 0.25, 0), f"peg at {(px, py)}"
            assert _in(peg_yaw, 0.0, np.pi / 2, 1e-9), f"peg yaw {peg_yaw}"
        if variant in ("D1", "D2"):
            assert np.linalg.norm(round_peg) > 5, "MimicGen's D1/D2 take the round peg out of the scene"
            assert np.hypot(nx - px, ny - py) > 0.11 + np.hypot(0.016, 0.016) - SETTLE_TOL, "nut over the peg"
    z = env.task.table_z
    for name in env.task.objects:  # resting on the table, not under it or thrown in the air
        if name != "peg":
            assert z < env.object_pose(name)[2, 3] < z + 0.1, f"{name} not on the table"


def object_positions(env: ManipulationEnv) -> np.ndarray:
    return np.stack([env.object_pose(name)[:3, 3] for name in env.task.objects])


# --- resets -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_reset_is_reproducible(task: str, variant: str) -> None:
    env = make_env(task, variant)
    env.reset(seed=5)
    s = env.get_state()
    env.reset(seed=11)
    other = env.get_state()
    env.reset(seed=5)
    np.testing.assert_array_equal(env.get_state(), s)
    fresh = make_env(task, variant)  # a second instance (another process, another worker) agrees
    fresh.reset(seed=5)
    np.testing.assert_array_equal(fresh.get_state(), s)
    # switching the variant at reset is the same as building the env with it
    switched = make_env(task, get_task(task).variants[0])
    switched.reset(seed=5, variant=variant)
    np.testing.assert_array_equal(switched.get_state(), s)
    assert not np.array_equal(other, s)


@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_different_seeds_move_the_objects(task: str, variant: str) -> None:
    env = make_env(task, variant)
    poses = []
    for seed in range(4):
        env.reset(seed=seed)
        poses.append(object_positions(env))
    for i in range(len(poses)):
        for j in range(i):
            assert np.abs(poses[i] - poses[j]).max() > 1e-4, f"seeds {i} and {j} give the same scene"


@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_reset_ranges_and_not_successful(task: str, variant: str) -> None:
    env = make_env(task, variant)
    for seed in range(25):
        env.reset(seed=seed)
        if task in OBJECT_OBS:
            check_reset_ranges(env)
        assert not env.is_success(), f"{task} {variant} is already solved at reset (seed {seed})"
        info = env.datagen_info()
        assert not any(info["subtask_term_signals"].values()), f"a subtask is done at reset (seed {seed})"


def test_variants_differ_in_spread() -> None:
    """D1 really widens stack's reset area (so the variants are not silently the same distribution)."""
    spread = {}
    for variant in ("D0", "D1"):
        env = make_env("stack", variant)
        xy = []
        for seed in range(30):
            env.reset(seed=seed)
            xy.append(object_positions(env)[:, :2])
        spread[variant] = np.abs(np.stack(xy)).max()
    assert spread["D0"] <= 0.08 + SETTLE_TOL < 0.12 < spread["D1"]


# --- observations -------------------------------------------------------------------------------------------
def _quat_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    return g.quat_to_matrix(torch.as_tensor(q_xyzw, dtype=torch.float64)).numpy()


@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_observation_keys_shapes_and_quaternions(task: str, variant: str) -> None:
    env = make_env(task, variant)
    obs = env.reset(seed=3)
    for _ in range(3):
        assert set(obs) == set(ROBOT_OBS) | {"object"}
        for key, shape in ROBOT_OBS.items():
            assert obs[key].shape == shape, f"{key} has shape {obs[key].shape}"
        for key, value in obs.items():
            assert value.dtype == np.float64 and np.isfinite(value).all(), key
        assert obs["object"].ndim == 1
        q = obs["robot0_eef_quat"]
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-9)
        if _ == 0:
            assert np.dot(q, np.roll(env.eef_quat_ref, -1)) >= 0, "eef quaternion not on the home orientation's side"
        T = env.eef_pose()
        np.testing.assert_allclose(_quat_matrix(q), T[:3, :3], atol=1e-9)  # (x, y, z, w), not MuJoCo's order
        np.testing.assert_allclose(obs["robot0_eef_pos"], T[:3, 3], atol=0)
        np.testing.assert_allclose(obs["robot0_joint_pos_cos"], np.cos(obs["robot0_joint_pos"]), atol=1e-15)
        np.testing.assert_allclose(obs["robot0_joint_pos_sin"], np.sin(obs["robot0_joint_pos"]), atol=1e-15)
        assert np.all(obs["robot0_gripper_qpos"] * [1, -1] >= -1e-3), "finger qpos signs (robosuite: +, -)"
        if task in OBJECT_OBS:
            size, layout = OBJECT_OBS[task]
            assert obs["object"].shape == (size,)
            for name, (ip, iq) in layout.items():
                Tobj = env.object_pose(name)
                np.testing.assert_allclose(obs["object"][ip:ip + 3], Tobj[:3, 3], atol=1e-12)
                qo = obs["object"][iq:iq + 4]
                assert np.linalg.norm(qo) == pytest.approx(1.0, abs=1e-9), f"{name} quaternion not unit"
                if _ == 0:  # the episode's first observation: identity's side; later ones follow the last
                    assert qo[3] >= 0, f"{name} quaternion not on identity's (w >= 0) side"
                np.testing.assert_allclose(_quat_matrix(qo), Tobj[:3, :3], atol=1e-9)
        obs, _, _, _ = env.step(np.array([0.3, -0.2, 0.1, 0.1, -0.2, 0.3, -1.0]))


# --- state --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_state_round_trip_and_replay(task: str, variant: str) -> None:
    env = make_env(task, variant)
    env.reset(seed=2)
    s0 = env.get_state()
    assert s0.dtype == np.float64 and s0.shape == (env.state_size,)
    actions = np.random.default_rng([3, len(task)]).uniform(-0.5, 0.5, (20, 7))

    def run() -> tuple[np.ndarray, np.ndarray]:
        states, obs = [], []
        for a in actions:
            o, _, _, _ = env.step(a)
            states.append(env.get_state())
            obs.append(np.concatenate(list(o.values())))
        return np.stack(states), np.stack(obs)

    env.set_state(s0)
    np.testing.assert_array_equal(env.get_state(), s0)
    first, obs_first = run()
    assert np.abs(first[-1] - s0).max() > 1e-3, "the actions did not move anything"
    mid = first[9]
    env.set_state(s0)
    second, obs_second = run()
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(obs_first, obs_second)
    # a state from the middle of the run restores that point exactly
    env.set_state(mid)
    np.testing.assert_array_equal(env.get_state(), mid)


def test_replay_from_recorded_state_matches_original_run() -> None:
    """base.py promises that a state and the actions that follow it replay bit-for-bit."""
    env = make_env("stack", "D0")
    env.reset(seed=2)
    s0 = env.get_state()
    actions = np.random.default_rng(4).uniform(-0.5, 0.5, (20, 7))
    original = []
    for a in actions:
        env.step(a)
        original.append(env.get_state())
    env.set_state(s0)
    replay = []
    for a in actions:
        env.step(a)
        replay.append(env.get_state())
    np.testing.assert_array_equal(np.stack(original), np.stack(replay))


@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_a_control_step_refreshes_what_set_state_recomputes(task: str, variant: str) -> None:
    """After a control step the env recomputes positions, frames and contacts but not the solver's forces (no
    mj_forward): what it observes is what set_state (with mj_forward) gives for the same state, and a full
    mj_forward after every step would not change the physics."""
    env, fresh, forward = make_env(task, variant), make_env(task, variant), make_env(task, variant)
    env.reset(seed=5)
    forward.reset(seed=5)
    for a in np.random.default_rng(6).uniform(-0.6, 0.6, (25, 7)):
        succ = env.act(a)
        forward.act(a)
        mujoco.mj_forward(forward.model, forward.data)
        np.testing.assert_array_equal(env.get_state(), forward.get_state())
        fresh.set_state(env.get_state())
        for name in ("site_xpos", "site_xmat", "xpos", "xquat", "xmat", "cam_xpos", "ten_length"):
            np.testing.assert_array_equal(getattr(env.data, name), getattr(fresh.data, name), err_msg=name)
        np.testing.assert_array_equal(env.data.contact.geom, fresh.data.contact.geom)
        np.testing.assert_array_equal(env.data.contact.dist, fresh.data.contact.dist)
        assert succ == fresh.is_success()
        for k, v in env.datagen_info()["subtask_term_signals"].items():
            assert v == fresh.datagen_info()["subtask_term_signals"][k]


def test_set_state_rejects_wrong_shape() -> None:
    env = make_env("stack")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="state must have shape"):
        env.set_state(np.zeros(env.state_size + 3))


def test_env_args_rebuild_the_environment() -> None:
    env = make_env("square", "D1", home_noise=0.01)
    env.reset(seed=4)
    args = env.env_args()
    assert args["env_name"] == "square" and args["env_kwargs"]["variant"] == "D1"
    rebuilt = ManipulationEnv(**args["env_kwargs"])
    rebuilt.reset(seed=4)
    np.testing.assert_array_equal(rebuilt.get_state(), env.get_state())


# --- datagen_info -------------------------------------------------------------------------------------------
def _assert_rigid(T: np.ndarray, what: str) -> None:
    assert T.shape == (4, 4), f"{what} has shape {T.shape}"
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9, err_msg=what)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("task,variant", CASES, ids=IDS)
def test_datagen_info(task: str, variant: str) -> None:
    env = make_env(task, variant)
    env.reset(seed=1)
    signals = {s.term_signal for s in env.task.subtasks if s.term_signal is not None}
    for _ in range(2):
        info = env.datagen_info()
        _assert_rigid(info["eef_pose"], "eef_pose")
        _assert_rigid(info["target_pose"], "target_pose")
        np.testing.assert_allclose(info["target_pose"], env.last_target, atol=0)
        np.testing.assert_allclose(info["eef_pose"], env.eef_pose(), atol=0)
        assert set(info["object_poses"]) == set(env.task.objects)
        for name, T in info["object_poses"].items():
            _assert_rigid(T, name)
            np.testing.assert_allclose(T, env.object_pose(name), atol=0)
        assert set(info["subtask_term_signals"]) == signals
        assert all(v in (0.0, 1.0) for v in info["subtask_term_signals"].values())
        assert info["gripper_action"].shape == (1,)
        env.step(np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]))
    # the record is a snapshot: stepping on does not change a dict already handed out
    before = env.datagen_info()
    env.step(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
    assert not np.allclose(before["target_pose"], env.datagen_info()["target_pose"])
    assert before["gripper_action"][0] == 1.0


# --- user errors --------------------------------------------------------------------------------------------
def test_unknown_task() -> None:
    with pytest.raises(UnknownNameError, match="unknown task 'tower'") as e:
        make_env("tower")
    for name in task_names():
        assert name in str(e.value), "the message should list the registered tasks"


def test_unknown_variant() -> None:
    with pytest.raises(UnknownNameError, match="no variant 'D7'") as e:
        make_env("stack", "D7")
    assert "D0" in str(e.value) and "D1" in str(e.value)
    env = make_env("stack")
    with pytest.raises(UnknownNameError, match="no variant 'D2'") as e:
        env.reset(seed=0, variant="D2")
    assert "D1" in str(e.value)


@pytest.mark.parametrize("shape", [(6,), (8,), (1, 7), ()])
def test_wrong_action_shape(shape: tuple[int, ...]) -> None:
    env = make_env("stack")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"action must have shape \(7,\)"):
        env.step(np.zeros(shape))


@pytest.mark.parametrize("kwargs,key", [
    ({"control_hz": 0}, "control_hz"),
    ({"control_hz": 30}, "control_hz"),  # 500 Hz physics is no multiple of 30 Hz control
    ({"home_noise": -1.0}, "home_noise"),
])
def test_env_config_validation(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        make_env("stack", **kwargs)
