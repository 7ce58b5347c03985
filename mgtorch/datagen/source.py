"""Source demonstrations as generation sees them, and their segmentation into subtasks.

Segmentation rule (MimicGen): subtask i ends at the first 0->1 transition of its termination signal at or after
the previous subtask's end (+1); the last subtask has no signal and runs to the end of the demo. Each
generation attempt shifts every non-final boundary by a random offset from the subtask's `term_offset_range`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from mgtorch.data.robomimic_io import list_demos, read_episode, validate_dataset
from mgtorch.envs.task import SubtaskSpec, Task
from mgtorch.errors import DatasetError


@dataclass
class SourceDemo:
    """datagen_info of one source demo, T steps. Poses are T_world_x [T, 4, 4] (float64)."""

    name: str
    eef_poses: np.ndarray
    target_poses: np.ndarray
    gripper: np.ndarray  # [T, 1]
    object_poses: dict[str, np.ndarray]
    signals: dict[str, np.ndarray]  # [T] in {0, 1}
    bounds: list[tuple[int, int]]  # [start, end) of each subtask, without offsets

    def __len__(self) -> int:
        return len(self.target_poses)


def subtask_boundaries(signals: dict[str, np.ndarray], subtasks: tuple[SubtaskSpec, ...], length: int,
                       where: str = "") -> list[tuple[int, int]]:
    """[start, end) of every subtask from the termination signals (MimicGen's rule)."""
    bounds, start = [], 0
    for spec in subtasks[:-1]:
        if spec.term_signal not in signals:
            raise DatasetError(f"{where}: no subtask signal {spec.term_signal!r} in datagen_info; "
                               f"found {sorted(signals)}. Was the file recorded for this task?")
        s = np.asarray(signals[spec.term_signal]) > 0.5
        rising = np.flatnonzero(s[1:] & ~s[:-1]) + 1
        rising = rising[rising >= start + 1]
        if len(rising) == 0:
            raise DatasetError(f"{where}: signal {spec.term_signal!r} never turns on after step {start}; "
                               f"the demo does not complete subtask {spec.name!r}. Drop it or re-annotate it.")
        end = int(rising[0])
        bounds.append((start, end))
        start = end
    if start >= length:
        raise DatasetError(f"{where}: the last subtask {subtasks[-1].name!r} is empty")
    bounds.append((start, length))
    return bounds


def offset_boundaries(bounds: list[tuple[int, int]], subtasks: tuple[SubtaskSpec, ...],
                      rng: np.random.Generator) -> list[tuple[int, int]]:
    """Shift each non-final boundary by a random offset from its subtask's `term_offset_range`."""
    ends = [e for _, e in bounds]
    length = ends[-1]
    for i, spec in enumerate(subtasks[:-1]):
        lo, hi = spec.term_offset_range
        ends[i] = ends[i] + int(rng.integers(lo, hi + 1)) if hi > lo or lo else ends[i]
    out, start = [], 0
    for i, e in enumerate(ends):
        e = length if i == len(ends) - 1 else min(max(e, start + 1), length - (len(ends) - 1 - i))
        out.append((start, e))
        start = e
    return out


def load_source_demos(path: str | Path, task: Task) -> list[SourceDemo]:
    """Read every demo's datagen_info from a robomimic HDF5 recorded for `task`."""
    validate_dataset(path)
    demos = []
    with h5py.File(path, "r") as f:
        for name in list_demos(path):
            ep = read_episode(f, name)
            info = ep.datagen_info or {}
            where = f"{path}:{name}"
            missing = [k for k in ("eef_pose", "target_pose", "gripper_action") if k not in info]
            if missing:
                raise DatasetError(f"{where} lacks datagen_info {missing}; source demos must be recorded with "
                                   f"mgtorch (python generate.py records them) or imported with their "
                                   f"datagen_info")
            objects = {o: info[f"object_poses/{o}"] for o in task.objects if f"object_poses/{o}" in info}
            if set(objects) != set(task.objects):
                raise DatasetError(f"{where}: datagen_info has object poses for {sorted(objects)}, task "
                                   f"{task.name!r} needs {list(task.objects)}")
            prefix = "subtask_term_signals/"
            signals = {k[len(prefix):]: v for k, v in info.items() if k.startswith(prefix)}
            bounds = subtask_boundaries(signals, task.subtasks, len(ep.actions), where)
            demos.append(SourceDemo(name, info["eef_pose"], info["target_pose"], info["gripper_action"],
                                    objects, signals, bounds))
    return demos
