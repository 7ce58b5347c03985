"""Two-arm generation (mgtorch/datagen/bimanual.py): DexMimicGen's subtask types as rules on what each arm executes,
checked on real attempts in the two-arm scene, and generated demos that replay to success from their files."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgtorch.adapt.base import Adapter, SegmentPlan
from mgtorch.adapt.registry import adapter_from_config
from mgtorch.datagen.bimanual import Command, attempt_bounds, generate_bimanual_attempt
from mgtorch.datagen.bimanual_source import BimanualSource, load_bimanual_sources
from mgtorch.datagen.config import AdaptConfig, DatagenConfig, GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.datagen.source import SourceDemo
from mgtorch.demos.bimanual import record_bimanual_sources
from mgtorch.envs.bimanual import registry
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.bimanual.task import ArmSubtask
from mgtorch.envs.bimanual.tasks.lift_tray import TwoArmLiftTray
from mgtorch.envs.bimanual.tasks.transport import TwoArmTransport
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import ConfigError, DatasetError


class LoggingAdapter(Adapter):
    """The transform adapter, keeping each call's inputs (the object frames that define the transform)."""

    def __init__(self) -> None:
        self.inner = adapter_from_config(AdaptConfig(name="transform"))
        self.calls: list[tuple[int, np.ndarray | None, np.ndarray | None]] = []

    def plan(self, src_targets, T_obj_src, T_obj_now, object_name, frame_offset=None) -> SegmentPlan:
        self.calls.append((len(src_targets), T_obj_src, T_obj_now))
        return self.inner.plan(src_targets, T_obj_src, T_obj_now, object_name, frame_offset)


def _run(task: str, source: Path, seed: int, **datagen) -> tuple[object, list[tuple[Command, Command]], LoggingAdapter]:
    env = BimanualEnv(task=task)
    env.reset(seed=500 + seed)
    trace: list[tuple[Command, Command]] = []
    adapter = LoggingAdapter()
    r = generate_bimanual_attempt(env, load_bimanual_sources(source, env.task), adapter, DatagenConfig(**datagen),
                                  np.random.default_rng(seed), trace=trace)
    return r, trace, adapter


def _ticks(trace, arm: int, subtask: str, phase: str) -> list[int]:
    return [t for t, cmds in enumerate(trace) if cmds[arm].subtask == subtask and cmds[arm].phase == phase]


def test_a_coordination_window_is_the_same_for_both_arms() -> None:
    spec = TwoArmLiftTray.arm_subtasks
    T = 90
    arms = tuple(SourceDemo("d", np.zeros((T, 4, 4)), np.zeros((T, 4, 4)), np.zeros((T, 1)), {}, {}, b)
                 for b in ([(0, 40), (40, T)], [(0, 52), (52, T)]))
    bounds = attempt_bounds([BimanualSource("d", arms)], tuple(tuple(replace(s, term_offset_range=(0, 0))
                                                                    for s in a) for a in spec),
                            np.random.default_rng(0))
    assert bounds[0][0] == [(0, 40), (52, T)] and bounds[1][0] == [(0, 52), (52, T)]


def test_a_sequential_window_starts_where_the_awaited_subtask_ended_in_the_source() -> None:
    T = 220
    arms = tuple(SourceDemo("d", np.zeros((T, 4, 4)), np.zeros((T, 4, 4)), np.zeros((T, 1)), {}, {}, b)
                 for b in ([(0, 40), (40, 70), (70, 150), (150, T)], [(0, 128), (128, T)]))
    specs = tuple(tuple(replace(s, term_offset_range=(0, 0)) for s in a) for a in TwoArmTransport.arm_subtasks)
    bounds = attempt_bounds([BimanualSource("d", arms)], specs, np.random.default_rng(0))
    # robot0's release waits for robot1's receive (ends 128); robot1's receive for carry (70), place for release
    assert bounds[0][0] == [(0, 40), (40, 70), (128, 150), (150, T)]
    assert bounds[1][0] == [(70, 128), (150, T)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coordination_one_source_one_transform_started_together_step_for_step(tray_source: Path, seed: int) -> None:
    r, trace, adapter = _run("two_arm_lift_tray", tray_source, seed)
    assert r.success, r.failed_subtask
    # src_demo_indices: robot0's subtasks, then robot1's; the lift is each arm's second
    assert r.src_demo_indices[1] == r.src_demo_indices[3]
    lifts = [c for c in adapter.calls if c[1] is not None][-2:]  # the coordination plans come last, both at once
    (n0, src0, now0), (n1, src1, now1) = lifts
    assert n0 == n1 and np.array_equal(src0, src1) and np.array_equal(now0, now1)
    for phase in ("transit", "segment"):
        assert _ticks(trace, 0, "lift", phase) == _ticks(trace, 1, "lift", phase)
    waits = _ticks(trace, 0, "lift", "wait") + _ticks(trace, 1, "lift", "wait")
    grasps = [_ticks(trace, a, f"grasp_handle{a}", "segment")[-1] for a in range(2)]
    # both go on on the step after the one on which the later arm arrived (which holds that one step)
    assert _ticks(trace, 0, "lift", "transit")[0] == max(grasps) + 2
    assert len(waits) == abs(grasps[0] - grasps[1]) + 2  # the earlier arm held its pose until then
    for a in range(2):
        held = [cmds[a].T for cmds in trace if cmds[a].phase == "wait"]
        assert all(np.array_equal(T, held[0]) for T in held)


def test_with_every_subtask_parallel_each_arm_goes_on_by_itself(tray_source: Path) -> None:
    starts = []
    for seed in range(4):
        _, trace, _ = _run("two_arm_lift_tray", tray_source, seed, subtask_types="parallel")
        assert not any(c.phase == "wait" for cmds in trace for c in cmds)
        for a in range(2):  # each arm's lift transit follows its own grasp segment directly
            assert _ticks(trace, a, "lift", "transit")[0] == _ticks(trace, a, f"grasp_handle{a}", "segment")[-1] + 1
        starts.append((_ticks(trace, 0, "lift", "transit")[0], _ticks(trace, 1, "lift", "transit")[0]))
    assert any(s0 != s1 for s0, s1 in starts)
    with pytest.raises(ConfigError, match="subtask_types"):
        DatagenConfig(subtask_types="mixed")


class SequentialTray(TwoArmLiftTray):
    """robot1 may start its grasp only once robot0 has finished its own."""

    name = "two_arm_lift_tray_sequential"
    arm_subtasks = (TwoArmLiftTray.arm_subtasks[0],
                    (ArmSubtask("grasp_handle1", object_ref="tray", term_signal="grasp1", term_offset_range=(5, 10),
                                kind="sequential", after="grasp_handle0"),
                     TwoArmLiftTray.arm_subtasks[1][1]))


def test_sequential_the_waiting_arm_holds_until_the_named_subtask_finished(tray_source: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry.BIMANUAL_TASKS, SequentialTray.name, SequentialTray)
    r, trace, _ = _run(SequentialTray.name, tray_source, 0)
    done0 = _ticks(trace, 0, "grasp_handle0", "segment")[-1]
    waits = _ticks(trace, 1, "grasp_handle1", "wait")
    assert waits == list(range(done0 + 1))  # from the first step until robot0's grasp segment has run
    assert _ticks(trace, 1, "grasp_handle1", "transit")[0] == done0 + 1
    held = [trace[t][1].T for t in waits]
    assert all(np.array_equal(T, held[0]) for T in held)
    assert r.success, r.failed_subtask


def test_a_sequential_subtask_must_name_a_subtask_of_the_other_arm(monkeypatch: pytest.MonkeyPatch) -> None:
    class Broken(SequentialTray):
        name = "two_arm_broken"
        arm_subtasks = (SequentialTray.arm_subtasks[0],
                        (replace(SequentialTray.arm_subtasks[1][0], after="grasp_handle9"),
                         SequentialTray.arm_subtasks[1][1]))

    monkeypatch.setitem(registry.BIMANUAL_TASKS, Broken.name, Broken)
    with pytest.raises(ConfigError, match="grasp_handle9"):
        BimanualEnv(task=Broken.name)


def test_a_single_arm_source_is_refused_by_name(stack_source: Path) -> None:
    with pytest.raises(DatasetError, match=r"actions.*14"):
        load_bimanual_sources(stack_source, TwoArmLiftTray())


@pytest.mark.parametrize("adapt", ["transform", "replay", "dmp"])
def test_generated_demos_replay_to_success_from_the_file(tray_source: Path, tmp_path: Path, adapt: str) -> None:
    cfg = GenerateConfig(task=TaskConfig(name="two_arm_lift_tray"), adapt=AdaptConfig(name=adapt),
                         source=str(tray_source), num_demos=2, max_attempts=8, out=str(tmp_path / "out"),
                         progress=False)
    stats = run_generation(cfg)
    assert stats["num_success"] == 2 and stats["physical_validity"]["num_demos"] == 2
    env = BimanualEnv(task="two_arm_lift_tray")
    with h5py.File(tmp_path / "out" / "demo.hdf5", "r") as f:
        for name in f["data"]:
            g = f["data"][name]
            assert g["actions"].shape[1] == 14 and g["datagen_info/target_pose"].shape[1:] == (2, 4, 4)
            assert "robot1_eef_pos" in g["obs"]
            env.reset_to(g["states"][0])
            for action, state in zip(g["actions"][()], g["states"][()], strict=True):
                assert np.array_equal(env.get_state(), state)
                ok = env.act(action)
            assert ok


def test_transport_hands_over_in_the_declared_order(tmp_path: Path) -> None:
    source = tmp_path / "transport.hdf5"
    record_bimanual_sources("two_arm_transport", "D0", 3, source, progress=False)
    r, trace, _ = _run("two_arm_transport", source, 0)
    assert r.success, r.failed_subtask
    assert _ticks(trace, 1, "receive", "transit")[0] == _ticks(trace, 0, "carry", "segment")[-1] + 1
    assert _ticks(trace, 0, "release", "transit")[0] == _ticks(trace, 1, "receive", "segment")[-1] + 1
    assert _ticks(trace, 1, "place", "transit")[0] == _ticks(trace, 0, "release", "segment")[-1] + 1


@pytest.mark.slow
def test_generate_py_records_the_two_arm_source_and_generates(tmp_path: Path) -> None:
    """`python generate.py task=two_arm_lift_tray` end to end, from a folder without a source file."""
    import os
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(repo / "generate.py"), "task=two_arm_lift_tray", "num_demos=2",
                           "num_source_demos=2", "out=gen", "progress=false", "hydra.run.dir=hydra"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=os.environ | {"PYTHONPATH": str(repo)})
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "data/source/two_arm_lift_tray_D0_hold10.hdf5").exists()
    with h5py.File(tmp_path / "gen" / "demo.hdf5", "r") as f:
        assert len(f["data"]) == 2 and f["data"].attrs["env_args"] and f["data/demo_0/actions"].shape[1] == 14


def test_single_arm_only_options_are_refused(tray_source: Path) -> None:
    env = BimanualEnv(task="two_arm_lift_tray")
    env.reset(seed=0)
    sources = load_bimanual_sources(tray_source, env.task)
    for cfg in (DatagenConfig(interpolate_from_last_target=False), DatagenConfig(abort_on_constraint=True)):
        with pytest.raises(ConfigError, match="single-arm options"):
            generate_bimanual_attempt(env, sources, LoggingAdapter(), cfg, np.random.default_rng(0))
