"""Checks of the scripted demonstrators and the source-demo recorder (mgtorch/demos/).

The scripts solve D0 reliably; `record_source_demos` writes robomimic's layout (read back with h5py directly,
not through mgtorch's reader); every kept demo replays from its recorded initial state to success; and the
recorded `datagen_info/target_pose` is exactly the controller target the recorded action produced.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch import geometry as g
from mgtorch.demos.record import EpisodeRecorder, RecordStats, SuccessHold, record_source_demos, run_actions
from mgtorch.demos.scripted import get_script
from mgtorch.envs.factory import make_env
from mgtorch.errors import ConfigError, SimulationError, UnknownNameError

TASKS = ("stack", "square")
NUM_DEMOS = 3
ROBOMIMIC_OBS = {"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_joint_pos",
                 "robot0_joint_pos_cos", "robot0_joint_pos_sin", "robot0_joint_vel", "object"}


# --- demonstrators ------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_scripted_demonstrator_solves_d0(task: str) -> None:
    env = make_env(task, "D0")
    script = get_script(task)
    outcomes = []
    for i in range(20):  # the seeds record_source_demos(seed=0) uses
        env.reset(seed=i)
        try:
            _, ok = run_actions(env, script(env, np.random.default_rng([0, i, 1])), env.task.horizon)
        except SimulationError:
            ok = False
        outcomes.append(ok)
    failed = [i for i, ok in enumerate(outcomes) if not ok]
    assert sum(outcomes) >= 18, f"{task}: {sum(outcomes)}/20 successes; failed seeds {failed}"


def test_unknown_script() -> None:
    with pytest.raises(UnknownNameError, match="no scripted demonstrator for task 'tower'"):
        get_script("tower")


def test_run_actions_stops_at_max_steps() -> None:
    env = make_env("stack")
    env.reset(seed=0)
    rec, ok = run_actions(env, (np.zeros(7) for _ in range(100)), max_steps=5)
    assert isinstance(rec, EpisodeRecorder) and len(rec) == 5 and not ok
    ep = rec.episode()
    assert ep.actions.shape == (5, 7) and ep.states.shape == (5, env.state_size)
    np.testing.assert_array_equal(ep.dones, [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(ep.initial_state, ep.states[0])


# --- recording ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=TASKS)
def recorded(request: pytest.FixtureRequest,
             tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path, RecordStats]:
    task = request.param
    path = tmp_path_factory.mktemp(task) / "source.hdf5"
    stats = record_source_demos(task, "D0", NUM_DEMOS, path, seed=0, progress=False)
    return task, path, stats


def test_recorder_stats_account_for_every_attempt(recorded: tuple[str, Path, RecordStats]) -> None:
    """Attempt i resets with seed i: the kept demos' seeds and the dropped attempts together are exactly
    range(num_attempts), each dropped seed really fails when its attempt is run again (or goes unstable: a
    problematic one), and the rate is kept / attempts."""
    task, path, stats = recorded
    assert stats.path == path and path.is_file()
    assert not path.with_name(path.name + ".partial").exists(), "the partial file was not moved into place"
    with h5py.File(path, "r") as f:
        kept = sorted(int(f["data"][name].attrs["seed"]) for name in f["data"])
    assert len(kept) == stats.num_demos == NUM_DEMOS
    dropped = sorted(set(range(stats.num_attempts)) - set(kept))
    assert kept[-1] == stats.num_attempts - 1 and len(dropped) == stats.num_attempts - stats.num_demos
    assert stats.success_rate == stats.num_demos / stats.num_attempts
    env, script, problematic = make_env(task, "D0"), get_script(task), 0
    for seed in dropped:
        env.reset(seed=seed)
        try:
            _, ok = run_actions(env, script(env, np.random.default_rng([0, seed, 1])), env.task.horizon)
        except SimulationError:
            ok, problematic = False, problematic + 1
        assert not ok, f"{task}: the attempt with seed {seed} succeeds but was dropped"
    assert problematic == stats.num_problematic


def test_robomimic_layout(recorded: tuple[str, Path, RecordStats]) -> None:
    task, path, stats = recorded
    env = make_env(task, "D0")
    with h5py.File(path, "r") as f:
        data = f["data"]
        demos = sorted(data, key=lambda n: int(n.split("_")[1]))
        assert demos == [f"demo_{i}" for i in range(NUM_DEMOS)]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == task and env_args["type"] == "mgtorch"
        assert env_args["env_kwargs"]["variant"] == "D0" and env_args["env_kwargs"]["task"] == task
        assert data.attrs["source"] == "scripted" and data.attrs["seed"] == 0
        total = 0
        seeds = []
        for name in demos:
            d = data[name]
            T = int(d.attrs["num_samples"])
            total += T
            seeds.append(int(d.attrs["seed"]))
            assert d["actions"].shape == (T, 7) and d["actions"].dtype == np.float64
            assert d["states"].shape == (T, env.state_size) and d["states"].dtype == np.float64
            assert d["rewards"].shape == (T,) and d["dones"].shape == (T,)
            dones, rewards = d["dones"][()], d["rewards"][()]
            assert dones[-1] == 1 and not dones[:-1].any()
            hold = int(data.attrs["success_hold_steps"])  # the default, 10
            first = int(np.argmax(rewards))
            assert hold == 10 and rewards[first:].all() and len(rewards) - first == hold + 1, \
                "recording stops once success has held for success_hold_steps steps"
            assert set(d["obs"]) == ROBOMIMIC_OBS and set(d["next_obs"]) == ROBOMIMIC_OBS
            for key in ROBOMIMIC_OBS:
                obs, nxt = d["obs"][key][()], d["next_obs"][key][()]
                assert obs.shape[0] == T and nxt.shape == obs.shape
                np.testing.assert_array_equal(nxt[:-1], obs[1:])
            np.testing.assert_array_equal(d["initial_state"][()], d["states"][0])
            info = d["datagen_info"]
            assert info["eef_pose"].shape == (T, 4, 4) and info["target_pose"].shape == (T, 4, 4)
            assert set(info["object_poses"]) == set(env.task.objects)
            for obj in env.task.objects:
                assert info["object_poses"][obj].shape == (T, 4, 4)
            signals = {s.term_signal for s in env.task.subtasks if s.term_signal is not None}
            assert set(info["subtask_term_signals"]) == signals
            for sig in signals:
                assert info["subtask_term_signals"][sig].shape == (T,)
            assert info["gripper_action"].shape == (T, 1)
            np.testing.assert_array_equal(info["gripper_action"][:, 0], d["actions"][:, 6])
            np.testing.assert_array_equal(info["eef_pose"][:, :3, 3], d["obs"]["robot0_eef_pos"][()])
        assert int(data.attrs["total"]) == total
        assert seeds == sorted(set(seeds)) and seeds[-1] == stats.num_attempts - 1


def _read(path: Path) -> tuple[dict, list[dict[str, np.ndarray]]]:
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        demos = []
        for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
            d = f["data"][name]
            demos.append({"actions": d["actions"][()], "initial_state": d["initial_state"][()],
                          "eef_pose": d["datagen_info/eef_pose"][()],
                          "target_pose": d["datagen_info/target_pose"][()],
                          "signals": {k: v[()] for k, v in d["datagen_info/subtask_term_signals"].items()}})
    return env_args, demos


def test_demos_replay_to_success(recorded: tuple[str, Path, RecordStats]) -> None:
    task, path, _ = recorded
    env_args, demos = _read(path)
    env = make_env(task, "D0")
    for i, demo in enumerate(demos):
        env.set_state(demo["initial_state"])
        for a in demo["actions"]:
            env.step(a)
        assert env.is_success(), f"{task} demo_{i} does not replay to success"


def test_actions_and_signals(recorded: tuple[str, Path, RecordStats]) -> None:
    task, path, _ = recorded
    _, demos = _read(path)
    for demo in demos:
        a = demo["actions"]
        assert np.isfinite(a).all() and np.abs(a).max() <= 1.0
        for name, sig in demo["signals"].items():  # a solved task passed through every subtask
            assert set(np.unique(sig)) <= {0.0, 1.0}
            assert sig[0] == 0.0 and sig.max() == 1.0, f"signal {name!r} never fired in a successful demo"


def test_target_pose_is_the_recorded_action_applied_to_the_recorded_pose(
        recorded: tuple[str, Path, RecordStats]) -> None:
    """target_pose[t] = (p + a[:3] s_p, exp(a[3:6] s_r) R) with (p, R) = eef_pose[t] and the file's scales."""
    task, path, _ = recorded
    env_args, demos = _read(path)
    ctrl = env_args["env_kwargs"]["controller"]
    for demo in demos:
        a, T_eef, T_target = demo["actions"], demo["eef_pose"], demo["target_pose"]
        p_ref = T_eef[:, :3, 3] + a[:, :3] * ctrl["max_dpos"]
        rv = torch.as_tensor(a[:, 3:6] * ctrl["max_drot"], dtype=torch.float64)
        dR = g.axis_angle_to_matrix(rv).numpy()
        R_ref = dR @ T_eef[:, :3, :3]
        np.testing.assert_allclose(T_target[:, :3, 3], p_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(T_target[:, :3, :3], R_ref, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(T_target[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (len(a), 1)))


def test_recording_is_reproducible(tmp_path: Path) -> None:
    a = record_source_demos("stack", "D0", 1, tmp_path / "a.hdf5", seed=3, progress=False)
    b = record_source_demos("stack", "D0", 1, tmp_path / "b.hdf5", seed=3, progress=False)
    assert a.num_attempts == b.num_attempts
    with h5py.File(a.path, "r") as fa, h5py.File(b.path, "r") as fb:
        for key in ("actions", "states", "datagen_info/target_pose"):
            np.testing.assert_array_equal(fa[f"data/demo_0/{key}"][()], fb[f"data/demo_0/{key}"][()])


def test_success_hold_counts_consecutive_successes() -> None:
    first = SuccessHold(0)
    assert [first.update(s) for s in (False, True)] == [False, True] and first.reached
    hold = SuccessHold(2)
    # a lapse restarts the count; the episode ends on the third success in a row; success stays latched
    ends = [hold.update(s) for s in (False, True, True, False, True, True, True)]
    assert ends == [False, False, False, False, False, False, True] and hold.reached
    with pytest.raises(ConfigError, match="success_hold_steps must be >= 0"):
        SuccessHold(-1)


def test_recording_goes_on_after_success_for_the_hold(tmp_path: Path) -> None:
    """With success_hold_steps=H each demo is the hold-0 demo of the same seed plus H more steps of the script,
    all successful, and its gripper is open for more than the one step that first broke the grasp."""
    hold = 6
    short = record_source_demos("stack", "D0", 2, tmp_path / "h0.hdf5", seed=0, progress=False,
                                success_hold_steps=0)
    held = record_source_demos("stack", "D0", 2, tmp_path / "h6.hdf5", seed=0, progress=False,
                               success_hold_steps=hold)
    assert short.num_attempts == held.num_attempts
    with h5py.File(short.path, "r") as fa, h5py.File(held.path, "r") as fb:
        assert int(fb["data"].attrs["success_hold_steps"]) == hold
        assert int(fa["data"].attrs["success_hold_steps"]) == 0
        for name in ("demo_0", "demo_1"):
            a, b = fa[f"data/{name}"], fb[f"data/{name}"]
            n = a["actions"].shape[0]
            assert b["actions"].shape[0] == n + hold
            np.testing.assert_array_equal(b["actions"][:n], a["actions"][()])
            np.testing.assert_array_equal(b["states"][:n], a["states"][()])
            rewards = b["rewards"][()]
            assert rewards[: n - 1].sum() == 0 and np.all(rewards[n - 1:] == 1)
            assert np.all(b["actions"][n - 1:, 6] < 0), "the script keeps the gripper open after release"
    env = make_env("stack")
    with h5py.File(held.path, "r") as f:  # the extra steps replay to the same successful end
        ep = f["data/demo_0"]
        env.set_state(ep["states"][0])
        oks = [env.step(a)[2] for a in ep["actions"][()]]
    assert all(oks[-hold - 1:])


def test_record_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="num_demos must be >= 1"):
        record_source_demos("stack", "D0", 0, tmp_path / "x.hdf5", progress=False)
    with pytest.raises(UnknownNameError, match="unknown task 'tower'"):
        record_source_demos("tower", "D0", 1, tmp_path / "x.hdf5", progress=False)
    with pytest.raises(ConfigError, match="success_hold_steps must be >= 0"):
        record_source_demos("stack", "D0", 1, tmp_path / "x.hdf5", progress=False, success_hold_steps=-1)
    assert not (tmp_path / "x.hdf5").exists()
    path = tmp_path / "short.hdf5"
    with pytest.raises(ConfigError, match="raise max_attempts"):
        record_source_demos("stack", "D0", 2, path, max_attempts=1, progress=False)
    assert not path.exists(), "a failed recording must not leave a finished-looking file"


# --- demonstrator styles ------------------------------------------------------------------------------------
def _grasp_points(path: Path) -> np.ndarray:
    """Each demo's grip site in the nut's frame at the first step the gripper is commanded closed, [N, 3]."""
    from mgtorch.datagen.source import load_source_demos
    from mgtorch.envs.registry import get_task

    points = []
    for demo in load_source_demos(path, get_task("square", "D0")):
        k = int(np.argmax(demo.gripper[:, 0] > 0))
        T = np.linalg.inv(demo.object_poses["nut"][k]) @ demo.eef_poses[k]
        points.append(T[:3, 3])
    return np.array(points)


def test_the_varied_square_demonstrator_spreads_its_grasps_and_still_succeeds(tmp_path: Path) -> None:
    """`style="varied"` records successful demos (kept only on success) whose grasps spread along and across the
    handle, where the clean demonstrator grasps the same spot of the nut every time."""
    from mgtorch.envs.tasks.square import HANDLE_X

    paths = {}
    for style in ("clean", "varied"):
        st = record_source_demos("square", "D0", 4, tmp_path / f"{style}.hdf5", seed=0, progress=False,
                                 style=style)
        assert st.num_demos == 4
        paths[style] = st.path
        with h5py.File(st.path, "r") as f:
            assert f["data"].attrs["style"] == style
    clean, varied = _grasp_points(paths["clean"]), _grasp_points(paths["varied"])
    # the clean grasp: 1 cm outwards of the handle's centre, on its axis (the pads settle it within a few mm)
    np.testing.assert_allclose(clean[:, :2], [[HANDLE_X + 0.01, 0.0]] * 4, atol=0.004)
    assert np.ptp(varied[:, 0]) > 2 * np.ptp(clean[:, 0]) + 0.004  # along the handle: a 2 cm range
    assert np.all(np.abs(varied[:, 1]) < 0.016)  # across: still on the 31.75 mm handle


def test_an_unknown_demonstrator_style_names_the_styles_there_are() -> None:
    from mgtorch.datagen.config import GenerateConfig
    from mgtorch.datagen.runner import resolve_paths
    from mgtorch.demos.scripted import demonstrator
    from mgtorch.envs.config import TaskConfig

    with pytest.raises(ConfigError, match=r"no 'varied' demonstrator for task 'stack'; styles for it: \['clean'\]"):
        demonstrator("stack", "varied")
    assert demonstrator("square", "clean") is get_script("square")
    cfg = GenerateConfig(task=TaskConfig("square", "D0"), source_style="varied")
    assert resolve_paths(cfg)[0] == Path("data/source/square_D0_hold10_varied.hdf5")
