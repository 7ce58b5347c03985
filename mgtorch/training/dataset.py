"""Fixed-length windows over the demos of a robomimic HDF5 file, with edge padding (robomimic-style)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from mgtorch.data.robomimic_io import (
    Episode,
    check_finite,
    list_demos,
    open_for_reading,
    read_dataset,
    read_env_args,
    read_masks,
)
from mgtorch.envs.registry import lookup_task
from mgtorch.envs.task import LOW_DIM_OBS_KEYS, PROPRIO_KEYS
from mgtorch.errors import DatasetError, UnknownNameError
from mgtorch.training.actions import DELTA_DIM, absolute_actions, check_action_space

DEFAULT_OBS_KEYS = LOW_DIM_OBS_KEYS  # a single-arm task's (Task.obs_keys); two-arm tasks read both arms'
TWO_ARM_ENV_TYPE = "mgtorch_bimanual"  # env_args["type"] of a two-arm env's file (BimanualEnv.env_args)


def task_obs_keys(task: str) -> tuple[str, ...]:
    """The low-dim keys a policy reads by default in ``task``: its ``Task.obs_keys`` (a two-arm task's: both
    arms' eef pose and gripper, then ``object``). An unknown task is an UnknownNameError naming the registered
    ones."""
    return tuple(lookup_task(task).obs_keys)


def task_proprio_keys(task: str) -> tuple[str, ...]:
    """The low-dim keys an image policy reads beside its cameras by default in ``task``: its
    ``Task.proprio_keys`` (every arm's eef position, eef quaternion and gripper joints, robot0's first)."""
    return tuple(lookup_task(task).proprio_keys)


def file_obs_keys(path: str | os.PathLike[str], proprio: bool = False) -> tuple[str, ...]:
    """The default keys of the file's task (:func:`task_obs_keys`, or with ``proprio`` an image policy's
    :func:`task_proprio_keys`); a file of no registered task: the single-arm ones."""
    task = file_task(read_env_args(path))
    if task is None:
        return PROPRIO_KEYS if proprio else DEFAULT_OBS_KEYS
    return task_proprio_keys(task) if proprio else task_obs_keys(task)


def file_task(env_args: dict) -> str | None:
    """The registered task a file's demos were recorded in (its ``env_args``), None for another environment's."""
    name = env_args.get("env_name")
    if env_args.get("type") not in ("mgtorch", TWO_ARM_ENV_TYPE) or not isinstance(name, str):
        return None
    try:
        lookup_task(name)
    except UnknownNameError:
        return None
    return name


def file_arms(env_args: dict) -> int:
    """How many arms the robot of a file's demos has: 2 for a two-arm env's file, else 1."""
    return 2 if env_args.get("type") == TWO_ARM_ENV_TYPE else 1


def obs_vector(obs: dict[str, np.ndarray], obs_keys: Sequence[str]) -> np.ndarray:
    """Concatenate the obs keys of one step into a flat float32 vector (the dataset's key order)."""
    missing = [k for k in obs_keys if k not in obs]
    if missing:
        raise DatasetError(f"observation has no key(s) {missing}; it has {sorted(obs)}")
    return np.concatenate([np.asarray(obs[k], dtype=np.float32).reshape(-1) for k in obs_keys])


def split_demos(path: str | os.PathLike[str], names: Sequence[str], split: str) -> list[str]:
    """Demo names of ``split`` ("train", "valid" or "all"): the file's masks, else a deterministic 90/10 split."""
    if split == "all":
        return list(names)
    masks = read_masks(path)
    if "train" in masks and "valid" in masks:
        return [n for n in names if n in set(masks[split])]
    n_valid = max(1, len(names) // 10) if len(names) > 1 else 0
    return list(names[: len(names) - n_valid]) if split == "train" else list(names[len(names) - n_valid :])


class SequenceDataset(Dataset):
    """Windows ``{"obs": [seq_len, D], "actions": [seq_len, A]}``; a window may hang ``pad_before`` steps
    over the start and ``pad_after`` over the end of a demo, filled by repeating the first / last step.

    ``action_space``: "delta" reads the file's actions (A = 7); "absolute" the controller targets of
    ``datagen_info/target_pose`` with the gripper column (A = 10, :mod:`mgtorch.training.actions`); a two-arm
    file's (env_args of type ``mgtorch_bimanual``) have both arms' (A = 14 / 20). ``obs_keys`` None: the
    default keys of the file's task (:func:`task_obs_keys`; a file of no registered task: the single-arm ones).

    Every demo of the file (all splits) is checked on load: the obs keys used, the actions (width 7 per arm) and, for
    "absolute", the target poses must be finite; a DatasetError names the file, demo, key and first bad step."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        obs_keys: Sequence[str] | None = None,
        seq_len: int = 1,
        pad_before: int = 0,
        pad_after: int = 0,
        split: str = "train",
        action_space: str = "delta",
    ) -> None:
        path = Path(path)
        self.action_space = check_action_space(action_space)
        if not path.is_file():
            raise DatasetError(
                f"no dataset at {path}; make one with `python generate.py task=<task>` "
                f"(or pass data.path=<file.hdf5>)"
            )
        if split not in ("train", "valid", "all"):
            raise DatasetError(f"split must be train, valid or all, got {split!r}")
        if obs_keys is None:
            obs_keys = file_obs_keys(path)
        self.path, self.obs_keys, self.seq_len = path, tuple(obs_keys), int(seq_len)
        self.pad_before, self.pad_after = int(pad_before), int(pad_after)
        # the obs keys it uses only: camera frames and next_obs stay on disk
        episodes, self.env_args, self.attrs = read_dataset(path, obs_keys=self.obs_keys, next_obs=False)
        self.arms = file_arms(self.env_args)
        names = list_demos(path)
        keep = set(split_demos(path, names, split))
        self.demo_names = [n for n in names if n in keep]
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        widths: dict[str, tuple[str, int]] = {}  # obs key -> (first demo, values per step)
        # every demo is checked, not only this split's: a bad held-out demo stops the train split's load too
        for name, ep in zip(names, episodes, strict=True):
            where = f"{path}:{name}"
            obs = self._checked_obs(ep.obs, len(ep.actions), where, widths, name)
            actions = self._checked_actions(ep, where)
            if name in keep:
                self.obs.append(obs)
                self.actions.append(actions)
        if not self.obs:
            raise DatasetError(f"{path} has no demos in split {split!r}")
        self.obs_dim = int(self.obs[0].shape[1])
        self.action_dim = int(self.actions[0].shape[1])
        # window start index s (may be negative) in demo d: s in [-pad_before, T - seq_len + pad_after]
        self.index: list[tuple[int, int]] = []
        for d, a in enumerate(self.actions):
            last = len(a) - self.seq_len + self.pad_after
            self.index.extend((d, s) for s in range(-self.pad_before, max(last, -self.pad_before) + 1))
        # the same windows as flat arrays, for batch(): demo d's steps start at row starts[d] of the concatenation
        lengths = np.array([len(a) for a in self.actions])
        self.starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self._window_demo = np.array([d for d, _ in self.index], dtype=np.int64)
        self._window_start = np.array([s for _, s in self.index], dtype=np.int64)
        self._lengths = lengths
        self._obs_flat = torch.from_numpy(np.concatenate(self.obs))
        self._actions_flat = torch.from_numpy(np.concatenate(self.actions))

    def _checked_obs(self, obs: dict[str, np.ndarray], T: int, where: str,
                     widths: dict[str, tuple[str, int]], name: str) -> np.ndarray:
        """[T, D] float32: the obs keys of one demo, each checked finite and as wide as in the first demo."""
        missing = [k for k in self.obs_keys if k not in obs]
        if missing:
            task = file_task(self.env_args)
            how = f"train in the task it was recorded in (task={task}) or name" if task else "name"
            raise DatasetError(f"{where} has no obs key(s) {missing}; it has {obs_keys_in(self.path, name)}; "
                               f"{how} the keys to read with ++policy.overrides.obs_keys=[...]")
        parts = []
        for k in self.obs_keys:
            with np.errstate(over="ignore"):  # checked after the cast, which turns 1e300 into inf
                x = np.asarray(obs[k], dtype=np.float32).reshape(T, -1)
            first, width = widths.setdefault(k, (where, x.shape[1]))
            if x.shape[1] != width:
                raise DatasetError(f"{where} obs/{k} has {x.shape[1]} values per step, {first} has {width}; "
                                   f"every demo of a dataset needs the same observation layout, regenerate it")
            check_finite(x, f"{where} obs/{k}", "repair or drop this demo, or regenerate the dataset")
            parts.append(x)
        return np.concatenate(parts, axis=1)

    def _checked_actions(self, ep: Episode, where: str) -> np.ndarray:
        """[T, A] float32 actions of one demo in ``self.action_space``, checked for width and finite values."""
        actions = np.asarray(ep.actions, dtype=np.float32)
        width = DELTA_DIM * self.arms
        if actions.ndim != 2 or actions.shape[1] != width:
            found = actions.shape[1] if actions.ndim == 2 else list(actions.shape[1:])
            arms = "" if self.arms == 1 else f" of each of the file's {self.arms} arms"
            raise DatasetError(f"{where} actions have width {found}, expected {width} (the OSC_POSE delta "
                               f"actions mgtorch's tasks take: position 3, axis-angle 3, gripper 1{arms}); train "
                               f"on a dataset that generate.py wrote")
        fix = "repair or drop this demo, or regenerate the dataset"
        check_finite(actions, f"{where} actions", fix)
        if self.action_space == "delta":
            return actions
        target = (ep.datagen_info or {}).get("target_pose")
        if target is None:
            raise DatasetError(f"{where} has no datagen_info/target_pose, the controller targets that "
                               f"action_space=absolute trains on; train it with action_space=delta")
        return absolute_actions(target, actions, where)

    def __len__(self) -> int:
        return len(self.index)

    def window(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        d, s = self.index[i]
        T = len(self.actions[d])
        idx = np.clip(np.arange(s, s + self.seq_len), 0, T - 1)
        return self.obs[d][idx], self.actions[d][idx]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        obs, actions = self.window(i)
        return {"obs": torch.from_numpy(obs), "actions": torch.from_numpy(actions)}

    def rows(self, indices: Sequence[int], steps: int | None = None) -> torch.Tensor:
        """``[len(indices), steps]`` rows of the demos' concatenated steps that windows ``indices`` read (their
        first ``steps`` steps, default ``seq_len``), padding by repeating a demo's first / last step."""
        i = np.asarray(indices, dtype=np.int64)
        d = self._window_demo[i]
        t = np.clip(self._window_start[i, None] + np.arange(steps or self.seq_len), 0, self._lengths[d, None] - 1)
        return torch.from_numpy(self.starts[d, None] + t)

    def batch(self, indices: Sequence[int]) -> dict[str, torch.Tensor]:
        """The windows ``indices`` stacked, ``{"obs": [B, seq_len, D], "actions": [B, seq_len, A]}``: one gather
        for the whole batch (equal to collating ``self[i]`` for each i)."""
        rows = self.rows(indices)
        return {"obs": self._obs_flat[rows], "actions": self._actions_flat[rows]}

    def all_steps(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Every step of every demo in the split (what the normalisers are fitted on)."""
        return torch.from_numpy(np.concatenate(self.obs)), torch.from_numpy(np.concatenate(self.actions))


def obs_keys_in(path: str | os.PathLike[str], demo: str) -> list[str]:
    """The keys under ``data/<demo>/obs`` of ``path`` (for error messages)."""
    with open_for_reading(path) as f:
        group = f.get(f"data/{demo}/obs")
        return sorted(group) if group is not None else []
