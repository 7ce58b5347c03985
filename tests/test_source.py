"""Segmentation and source loading (mgtorch/datagen/source.py).

Boundaries are checked against hand-made signals (MimicGen's rule: a subtask ends at the first 0 -> 1 transition
of its signal after the previous end), offsets statistically over many draws, and source files for the errors a
user can cause.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgtorch.data.robomimic_io import list_demos, read_dataset, read_episode, write_dataset
from mgtorch.datagen.source import load_source_demos, offset_boundaries, subtask_boundaries
from mgtorch.envs.registry import get_task
from mgtorch.envs.task import SubtaskSpec
from mgtorch.errors import DatasetError
from tests.sources import NUM_SOURCES, recorded_source

# ------------------------------------------------------------------------------------------- helpers


def specs(*ranges: tuple[int, int]) -> tuple[SubtaskSpec, ...]:
    """Subtasks s0, s1, ... with signals sig0, sig1, ...; the last has no signal."""
    n = len(ranges)
    return tuple(SubtaskSpec(f"s{i}", None, f"sig{i}" if i < n - 1 else None, r) for i, r in enumerate(ranges))


def signal(length: int, on: list[tuple[int, int]]) -> np.ndarray:
    """0/1 signal of `length` steps that is 1 on each [a, b)."""
    s = np.zeros(length)
    for a, b in on:
        s[a:b] = 1.0
    return s


# -------------------------------------------------------------------------------------- segmentation


def test_boundaries_first_rising_edge_after_previous_end() -> None:
    L = 20
    # sig0 rises at 4 (and again at 12); sig1 rises at 4 (before the previous end + 1) and at 9
    sigs = {"sig0": signal(L, [(4, 7), (12, 14)]), "sig1": signal(L, [(4, 6), (9, 11)])}
    assert subtask_boundaries(sigs, specs((0, 0), (0, 0), (0, 0)), L) == [(0, 4), (4, 9), (9, 20)]


def test_boundaries_rising_edge_at_previous_end_plus_one_counts() -> None:
    L = 12
    sigs = {"sig0": signal(L, [(3, 5)]), "sig1": signal(L, [(4, 6)])}  # sig1 rises at 3 + 1
    assert subtask_boundaries(sigs, specs((0, 0), (0, 0), (0, 0)), L) == [(0, 3), (3, 4), (4, 12)]


def test_boundaries_rising_edge_at_previous_end_does_not_count() -> None:
    L = 12
    sigs = {"sig0": signal(L, [(3, 5)]), "sig1": signal(L, [(3, 5)])}  # sig1 rises at the end of s0 only
    with pytest.raises(DatasetError, match="sig1"):
        subtask_boundaries(sigs, specs((0, 0), (0, 0), (0, 0)), L)


def test_boundaries_signal_on_at_t0_is_not_a_transition() -> None:
    L = 15
    sig = signal(L, [(0, 3), (8, 10)])  # on at t=0: its first 0->1 transition is at 8
    assert subtask_boundaries({"sig0": sig}, specs((0, 0), (0, 0)), L) == [(0, 8), (8, 15)]
    with pytest.raises(DatasetError, match="never turns on"):
        subtask_boundaries({"sig0": signal(L, [(0, L)])}, specs((0, 0), (0, 0)), L)


def test_boundaries_missing_or_never_on_signal_raises() -> None:
    L = 10
    with pytest.raises(DatasetError, match=r"no subtask signal 'sig0'.*found \['other'\]"):
        subtask_boundaries({"other": signal(L, [(3, 5)])}, specs((0, 0), (0, 0)), L, where="f.hdf5:demo_0")
    with pytest.raises(DatasetError, match=r"f\.hdf5:demo_0.*'sig0' never turns on.*'s0'"):
        subtask_boundaries({"sig0": np.zeros(L)}, specs((0, 0), (0, 0)), L, where="f.hdf5:demo_0")


def test_offset_boundaries_ordered_in_range_and_covering() -> None:
    bounds = [(0, 30), (30, 50), (50, 100)]
    sp = specs((10, 20), (5, 10), (0, 0))
    rng = np.random.default_rng(0)
    seen: list[set[int]] = [set(), set()]
    for _ in range(500):
        out = offset_boundaries(bounds, sp, rng)
        assert out[0][0] == 0 and out[-1][1] == 100
        assert all(out[i][1] == out[i + 1][0] for i in range(len(out) - 1))
        assert all(s < e for s, e in out)
        for i, (lo, hi) in enumerate([(10, 20), (5, 10)]):
            offset = out[i][1] - bounds[i][1]
            assert lo <= offset <= hi
            seen[i].add(offset)
    assert seen == [set(range(10, 21)), set(range(5, 11))]  # every offset of the range is drawn
    # the zero range leaves the boundaries where they were
    assert offset_boundaries(bounds, specs((0, 0), (0, 0), (0, 0)), rng) == bounds


def test_offset_boundaries_clamped_near_the_end_stay_ordered_and_non_empty() -> None:
    bounds = [(0, 95), (95, 98), (98, 100)]
    sp = specs((10, 20), (10, 20), (0, 0))
    rng = np.random.default_rng(1)
    for _ in range(50):
        out = offset_boundaries(bounds, sp, rng)
        assert out[0][0] == 0 and out[-1][1] == 100
        assert all(out[i][1] == out[i + 1][0] for i in range(len(out) - 1))
        assert all(s < e for s, e in out)


# ---------------------------------------------------------------------------------------- source files


@pytest.mark.parametrize("task", ["stack", "square"])
def test_load_source_demos_bounds_follow_the_signals(task: str, tmp_path_factory: pytest.TempPathFactory
                                                     ) -> None:
    path = recorded_source(tmp_path_factory, task)
    t = get_task(task)
    demos = load_source_demos(path, t)
    assert [d.name for d in demos] == list_demos(path) and len(demos) == NUM_SOURCES[task]
    for d in demos:
        ep = read_episode(path, d.name)
        T = ep.num_samples
        assert len(d) == T and d.target_poses.shape == d.eef_poses.shape == (T, 4, 4)
        assert d.gripper.shape == (T, 1) and set(d.object_poses) == set(t.objects)
        np.testing.assert_array_equal(d.target_poses, ep.datagen_info["target_pose"])
        # contiguous cover of [0, T)
        assert d.bounds[0][0] == 0 and d.bounds[-1][1] == T
        assert all(d.bounds[i][1] == d.bounds[i + 1][0] for i in range(len(d.bounds) - 1))
        for (_, end), spec in zip(d.bounds[:-1], t.subtasks[:-1], strict=True):
            s = d.signals[spec.term_signal]
            assert s[end] == 1 and s[end - 1] == 0, f"{d.name}: boundary {end} is not a 0->1 transition"
        # the first subtask ends at the signal's first rising edge
        s = d.signals[t.subtasks[0].term_signal] > 0.5
        assert d.bounds[0][1] == int(np.flatnonzero(s[1:] & ~s[:-1])[0]) + 1


def _rewrite(src: Path, dst: Path, edit) -> Path:
    episodes, env_args, _ = read_dataset(src)
    for ep in episodes:
        edit(ep)
    return write_dataset(dst, episodes, env_args)


def test_source_without_datagen_info_raises(stack_source: Path, tmp_path: Path) -> None:
    path = _rewrite(stack_source, tmp_path / "plain.hdf5", lambda ep: setattr(ep, "datagen_info", None))
    with pytest.raises(DatasetError, match="lacks datagen_info"):
        load_source_demos(path, get_task("stack"))


def test_source_without_subtask_signal_raises(stack_source: Path, tmp_path: Path) -> None:
    def drop_signal(ep) -> None:
        del ep.datagen_info["subtask_term_signals/grasp"]

    path = _rewrite(stack_source, tmp_path / "nosignal.hdf5", drop_signal)
    with pytest.raises(DatasetError, match="no subtask signal 'grasp'"):
        load_source_demos(path, get_task("stack"))


def test_source_of_another_task_raises(stack_source: Path) -> None:
    with pytest.raises(DatasetError, match="needs"):
        load_source_demos(stack_source, get_task("square"))


def test_source_not_a_dataset_raises(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not found"):
        load_source_demos(tmp_path / "missing.hdf5", get_task("stack"))
