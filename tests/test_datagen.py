"""The generation pipeline below the job: config validation and one generation attempt
(mgtorch/datagen/{config,generator}.py; segmentation and source loading: tests/test_source.py; selection:
tests/test_selection.py).

The attempt is checked against first principles: replaying a source demo from its own initial state without
noise or transit must reproduce its controller targets; the transit (MimicGen's waypoints: n poses at
k / (n + 1), the segment's first pose once, the next transit from the last planned target) against
hand-computed interpolation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgtorch.adapt.registry import get_adapter
from mgtorch.data.robomimic_io import read_episode
from mgtorch.datagen.config import DatagenConfig, GenerateConfig
from mgtorch.datagen.generator import generate_attempt, transit_poses
from mgtorch.datagen.source import SourceDemo, load_source_demos, offset_boundaries
from mgtorch.demos.record import record_source_demos
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.task import SubtaskSpec
from mgtorch.errors import ConfigError


@pytest.fixture(scope="module")
def stack_env() -> ManipulationEnv:
    return ManipulationEnv(task="stack", variant="D0")


@pytest.fixture(scope="module")
def stack_sources(stack_source: Path, stack_env: ManipulationEnv) -> list[SourceDemo]:
    return load_source_demos(stack_source, stack_env.task)


# ---------------------------------------------------------------------------------------------- config


@pytest.mark.parametrize("kwargs, key", [
    ({"action_noise": 2.0}, "datagen.action_noise"),
    ({"action_noise": -0.1}, "datagen.action_noise"),
    ({"nn_k": 0}, "datagen.nn_k"),
    ({"select_pos_weight": -1.0}, "datagen.select_pos_weight"),
    ({"select_rot_weight": -1.0}, "datagen.select_rot_weight"),
    ({"num_interpolation_steps": -1}, "datagen.num_interpolation_steps"),
    ({"num_fixed_steps": -1}, "datagen.num_fixed_steps"),
    ({"transit_noise": -0.5}, "datagen.transit_noise"),
    ({"max_steps": -1}, "datagen.max_steps"),
    ({"success_hold_steps": -1}, "datagen.success_hold_steps"),
    ({"subtask_term_offset_range": [[10, 20], [1, 2]]}, "datagen.subtask_term_offset_range"),
    ({"subtask_term_offset_range": [[20, 10], [0, 0]]}, "datagen.subtask_term_offset_range"),
    ({"subtask_term_offset_range": [[-1, 2], [0, 0]]}, "datagen.subtask_term_offset_range"),
    ({"subtask_term_offset_range": [[1, 2, 3], [0, 0]]}, "datagen.subtask_term_offset_range"),
])
def test_datagen_config_rejects_out_of_range(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        DatagenConfig(**kwargs)


@pytest.mark.parametrize("kwargs, key", [
    ({"num_demos": 0}, "num_demos"),
    ({"num_source_demos": 0}, "num_source_demos"),
    ({"max_attempts": -1}, "max_attempts"),
    ({"workers": 0}, "workers"),
    ({"workers": 65}, "workers"),
])
def test_generate_config_rejects_out_of_range(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{key}="):
        GenerateConfig(**kwargs)


def test_configs_keep_edge_values_and_default_to_mimicgens_knobs() -> None:
    """The range checks admit their bounds and keep what they admit; the defaults are MimicGen's
    (../shared/REFERENCE.md): nearest-neighbour object selection among 3, one source per attempt, 5
    interpolation steps from the last target and no fixed steps, Gaussian noise 0.05 on the arm actions, the
    offset range the task declares, and robosuite's 10-step success hold."""
    edge = DatagenConfig(action_noise=0.0, nn_k=1, num_interpolation_steps=0, select_rot_weight=0.0,
                         subtask_term_offset_range=[[5, 10], [0, 0]])
    assert (edge.action_noise, edge.nn_k, edge.num_interpolation_steps, edge.select_rot_weight) == (0.0, 1, 0, 0.0)
    assert edge.subtask_term_offset_range == [[5, 10], [0, 0]]
    assert DatagenConfig(action_noise=1.0).action_noise == 1.0
    run = GenerateConfig(workers=64, num_demos=1)
    assert (run.workers, run.num_demos) == (64, 1)
    d = DatagenConfig()
    assert (d.selection, d.nn_k, d.select_src_per_subtask) == ("nearest_neighbor_object", 3, False)
    assert (d.num_interpolation_steps, d.num_fixed_steps, d.interpolate_from_last_target) == (5, 0, True)
    assert (d.action_noise, d.transit_noise, d.subtask_term_offset_range) == (0.05, 0.0, None)
    assert d.success_hold_steps == 10 and d.stop_on_success


# ------------------------------------------------------------------------------------- one attempt


def test_generate_attempt_stack_success_rate_and_fields(stack_env: ManipulationEnv,
                                                        stack_sources: list[SourceDemo]) -> None:
    cfg = DatagenConfig()
    adapter = get_adapter("transform")
    names = [s.name for s in stack_env.task.subtasks]
    successes = 0
    for a in range(10):
        stack_env.reset(seed=1000 + a)
        r = generate_attempt(stack_env, stack_sources, adapter, cfg, np.random.default_rng([0, a]))
        successes += r.success
        assert not r.problematic and r.error == ""
        if r.success:
            assert r.failed_subtask is None
        else:
            assert r.failed_subtask in names
        assert r.recorder is not None and len(r.recorder) == r.num_steps > 0
        assert r.num_steps <= stack_env.task.horizon
        # one source demo for the whole attempt unless select_src_per_subtask
        assert len(r.src_demo_indices) == len(r.subtask_steps) >= 1
        assert len(set(r.src_demo_indices)) == 1 and 0 <= r.src_demo_indices[0] < len(stack_sources)
        assert r.subtask_steps == sorted(r.subtask_steps) and r.subtask_steps[-1] == r.num_steps
        ep = r.recorder.episode()
        assert ep.num_samples == r.num_steps and ep.states.shape[0] == r.num_steps
        assert np.all(np.abs(ep.actions) <= 1.0) and ep.actions.shape == (r.num_steps, 7)
        assert bool(ep.rewards[-1]) == r.success  # stop_on_success: a success ends the episode
        assert ep.datagen_info["target_pose"].shape == (r.num_steps, 4, 4)
    assert successes >= 7, f"only {successes}/10 stack D0 attempts succeeded"


def test_generate_attempt_goes_on_for_the_success_hold(stack_env: ManipulationEnv,
                                                      tmp_path_factory: pytest.TempPathFactory) -> None:
    """success_hold_steps=H: a successful attempt is the hold-0 attempt of the same scene and noise draws plus the
    next H steps of the source's tail, every one of them successful."""
    path = tmp_path_factory.mktemp("hold") / "stack_hold8.hdf5"
    record_source_demos("stack", "D0", 3, path, seed=0, progress=False, success_hold_steps=8)
    sources = load_source_demos(path, stack_env.task)
    adapter = get_adapter("transform")
    hold = 5
    checked = 0
    for a in range(4):
        runs = []
        for h in (0, hold):
            stack_env.reset(seed=2000 + a)
            runs.append(generate_attempt(stack_env, sources, adapter, DatagenConfig(success_hold_steps=h),
                                         np.random.default_rng([1, a])))
        short, held = runs
        assert short.success == held.success
        if not short.success:
            continue
        checked += 1
        a0, a1 = short.recorder.episode(), held.recorder.episode()
        n = a0.num_samples
        assert a1.num_samples == held.num_steps == n + hold and held.subtask_steps[-1] == n + hold
        np.testing.assert_array_equal(a1.actions[:n], a0.actions)
        assert a0.rewards[:-1].sum() == 0 and np.all(a1.rewards[n - 1:] == 1)
        assert np.all(a1.actions[n - 1:, 6] < 0)  # the source's tail keeps the gripper open
    assert checked >= 2, f"only {checked}/4 attempts succeeded"


def test_generate_source_path_names_the_hold() -> None:
    from mgtorch.datagen.runner import resolve_paths
    assert resolve_paths(GenerateConfig())[0] == Path("data/source/stack_D0_hold10.hdf5")
    at_success = GenerateConfig(datagen=DatagenConfig(success_hold_steps=0))
    assert resolve_paths(at_success)[0] == Path("data/source/stack_D0.hdf5")
    assert resolve_paths(GenerateConfig(source="x.hdf5", datagen=DatagenConfig(success_hold_steps=10)))[0] \
        == Path("x.hdf5")


def test_generate_attempt_without_recording(stack_env: ManipulationEnv,
                                            stack_sources: list[SourceDemo]) -> None:
    """Recording only watches: the same scene and draws give the same attempt, step for step, without it."""
    runs = []
    for record in (True, False):
        stack_env.reset(seed=7)
        r = generate_attempt(stack_env, stack_sources, get_adapter("transform"), DatagenConfig(),
                             np.random.default_rng(7), record=record)
        runs.append((r, stack_env.get_state()))
    (recorded, end_recorded), (bare, end_bare) = runs
    assert bare.recorder is None and recorded.recorder is not None and bare.num_steps > 0
    assert (bare.success, bare.num_steps, bare.subtask_steps, bare.src_demo_indices) == (
        recorded.success, recorded.num_steps, recorded.subtask_steps, recorded.src_demo_indices)
    np.testing.assert_array_equal(end_bare, end_recorded)


def test_generate_attempt_offset_ranges_must_match_subtasks(stack_env: ManipulationEnv,
                                                            stack_sources: list[SourceDemo]) -> None:
    stack_env.reset(seed=0)
    with pytest.raises(ConfigError, match="subtask_term_offset_range has 1 entries"):
        generate_attempt(stack_env, stack_sources, get_adapter("transform"),
                         DatagenConfig(subtask_term_offset_range=[[0, 0]]), np.random.default_rng(0))


@pytest.mark.parametrize("index", [0, 2])
def test_replaying_a_source_on_its_own_scene_reproduces_its_targets(
        index: int, stack_source: Path, stack_env: ManipulationEnv, stack_sources: list[SourceDemo]) -> None:
    """No noise, no transit, no offsets, replay adapter, the demo's own start state: the generated targets are
    the source's targets, so the attempt retraces the source demo (and succeeds as it did)."""
    src = stack_sources[index]
    ep = read_episode(stack_source, src.name)
    cfg = DatagenConfig(action_noise=0.0, num_interpolation_steps=0, subtask_term_offset_range=[[0, 0], [0, 0]],
                        selection="random")
    stack_env.set_state(ep.start_state)
    r = generate_attempt(stack_env, [src], get_adapter("replay"), cfg, np.random.default_rng(0))
    assert r.success and r.num_steps == len(src)
    info = r.recorder.episode().datagen_info
    np.testing.assert_allclose(info["target_pose"], src.target_poses, atol=1e-6)
    np.testing.assert_allclose(info["eef_pose"], src.eef_poses, atol=1e-4)
    np.testing.assert_array_equal(info["gripper_action"], src.gripper)
    # the same targets from the same states need the same delta actions; step 0 is looser because env.step
    # leaves the measured pose one physics substep behind qpos, while set_state recomputes it
    actions = r.recorder.episode().actions
    np.testing.assert_allclose(actions[1:], ep.actions[1:], atol=1e-6)
    np.testing.assert_allclose(actions[0], ep.actions[0], atol=1e-3)


# ------------------------------------------------------------------------------------------- transit


def rodrigues(v: np.ndarray) -> np.ndarray:
    """exp of a rotation vector, in numpy (independent of mgtorch.geometry)."""
    t = np.linalg.norm(v)
    if t < 1e-12:
        return np.eye(3)
    k = v / t
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(t) * K + (1.0 - np.cos(t)) * K @ K


def rotvec(R: np.ndarray) -> np.ndarray:
    """log of a rotation (angle below pi), in numpy."""
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return w * (angle / np.sin(angle)) if angle > 1e-9 else w


@pytest.mark.parametrize("n, fixed", [(1, 0), (5, 0), (4, 2), (0, 3), (0, 0)])
def test_transit_poses_are_n_steps_at_k_over_n_plus_1_then_fixed_copies(n: int, fixed: int) -> None:
    """Positions at p_from + k / (n + 1) (p_to - p_from) and rotations exp(k / (n + 1) log(R_to R_from^T)) R_from,
    k = 1..n; then `fixed` copies of T_to. T_to itself is not a transit pose (the segment executes it)."""
    rng = np.random.default_rng(n + 10 * fixed)
    T_from, T_to = np.eye(4), np.eye(4)
    T_from[:3, :3], T_from[:3, 3] = rodrigues(rng.normal(size=3)), rng.normal(size=3)
    T_to[:3, :3], T_to[:3, 3] = rodrigues(rng.uniform(0.3, 0.9) * rng.normal(size=3)) @ T_from[:3, :3], \
        rng.normal(size=3)
    out = transit_poses(T_from, T_to, n, fixed)
    assert out.shape == (n + fixed, 4, 4)
    delta = rotvec(T_to[:3, :3] @ T_from[:3, :3].T)
    for k in range(1, n + 1):
        a = k / (n + 1)
        np.testing.assert_allclose(out[k - 1, :3, 3], T_from[:3, 3] + a * (T_to[:3, 3] - T_from[:3, 3]), atol=1e-12)
        np.testing.assert_allclose(out[k - 1, :3, :3], rodrigues(a * delta) @ T_from[:3, :3], atol=1e-9)
        assert np.linalg.norm(out[k - 1, :3, 3] - T_to[:3, 3]) > 0.0
    np.testing.assert_array_equal(out[n:], np.repeat(T_to[None], fixed, axis=0))


def test_attempt_sends_the_first_pose_once_and_chains_transits_from_planned_targets(
        stack_source: Path, stack_env: ManipulationEnv, stack_sources: list[SourceDemo]) -> None:
    """Per subtask: n transit steps at k / (n + 1), then the segment's poses 0..L-1, n + L steps with no pose
    sent twice; the second transit starts from the first segment's last planned pose, not the noisy target the
    controller was given. A replayed source on its own scene (the robot retraces the demo, so nothing is knocked
    over and no target is clipped), transits without noise: the controller targets they record are the plan."""
    n = 20
    src = stack_sources[0]
    start_state = read_episode(stack_source, src.name).start_state
    ranges = [[15, 15], [0, 0]]  # a fixed offset: the second transit starts with the cube lifted
    specs = tuple(SubtaskSpec(s.name, s.object_ref, s.term_signal, (lo, hi), s.holds)
                  for s, (lo, hi) in zip(stack_env.task.subtasks, ranges, strict=True))
    bounds = offset_boundaries(src.bounds, specs, np.random.default_rng(0))
    planned = [src.target_poses[b0:b1] for b0, b1 in bounds]  # replay plans the source's own targets
    for noise in (0.0, 0.05):
        cfg = DatagenConfig(num_interpolation_steps=n, subtask_term_offset_range=ranges, stop_on_success=False,
                            max_steps=10_000, transit_noise=0.0, action_noise=noise, selection="random")
        stack_env.set_state(start_state)
        T_start = stack_env.last_target.copy()
        r = generate_attempt(stack_env, [src], get_adapter("replay"), cfg, np.random.default_rng(5))
        assert not r.problematic
        assert np.diff([0, *r.subtask_steps]).tolist() == [n + len(p) for p in planned]
        sent = r.recorder.episode().datagen_info["target_pose"]
        starts = [0, *r.subtask_steps[:-1]]
        for i, (s, T_from) in enumerate(zip(starts, [T_start, planned[0][-1]], strict=True)):
            expected = transit_poses(T_from, planned[i][0], n)
            np.testing.assert_allclose(sent[s:s + n], expected, atol=1e-7, err_msg=f"transit {i}, noise {noise}")
            if noise == 0:  # the segment follows at once: tick 0 is its first pose, tick 1 its second
                np.testing.assert_allclose(sent[s + n:s + n + 2], planned[i][:2], atol=1e-7)
        if noise > 0:  # the executed last target is off the plan, so the chained start above is the planned one
            assert np.linalg.norm(sent[starts[1] - 1, :3, 3] - planned[0][-1][:3, 3]) > 1e-4
