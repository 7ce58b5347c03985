"""robomimic-layout HDF5: the layout, the Episode record and the helpers reader and writer share.

Layout (what robomimic's ``SequenceDataset`` reads, plus MimicGen's ``datagen_info``)::

    data                        attrs: total (sum of num_samples), env_args (JSON string), extra attrs
    data/demo_<i>               attrs: num_samples = T, the episode's attrs
        actions     [T, A]      states  [T, S] float64, flat MuJoCo state at the start of each step
        rewards     [T]         dones   [T] int64
        obs/<key>   [T, ...]    next_obs/<key> [T, ...]
        datagen_info/<key>      [T, ...]; a "/" in a key nests groups ("object_poses/cubeA" [T, 4, 4])
        initial_state [S]       only when the episode carries one (else states[0] is the initial state)
    mask/<name>                 demo names as fixed-length bytes ("S"), e.g. mask/train, mask/valid: the
                                split robomimic's split_train_val.py writes (mgtorch/data/split.py)

``num_samples`` is the last thing written into a demo group: it marks the demo as complete, which is how
a resumed :class:`DatasetWriter` tells a finished demo from one that a crash cut short.
"""

from __future__ import annotations

import errno
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mgtorch.errors import DatasetError

PathLike = str | os.PathLike[str]

_DEMO_RE = re.compile(r"demo_(\d+)")
_RESERVED_DATA_ATTRS = ("total", "env_args")
_RECORD_HINT = "make it with `python generate.py` (README, Generating data)"


@dataclass
class Episode:
    """One demonstration of T steps (numpy arrays, leading dimension T everywhere but ``initial_state``).

    actions [T, A]; states [T, S] float64 flat MuJoCo state at the start of each step; obs key -> [T, ...];
    rewards [T]; dones [T] int; datagen_info key -> [T, ...] ("/" in a key nests groups);
    next_obs key -> [T, ...] (None: the writer derives it from obs); attrs: per-demo HDF5 attrs
    (str, int, float, bool or numeric arrays); initial_state [S] (None: states[0] is the initial state).
    """

    actions: np.ndarray
    states: np.ndarray
    obs: dict[str, np.ndarray]
    rewards: np.ndarray
    dones: np.ndarray
    datagen_info: dict[str, np.ndarray] | None = None
    next_obs: dict[str, np.ndarray] | None = None
    attrs: dict[str, Any] = field(default_factory=dict)
    initial_state: np.ndarray | None = None

    @property
    def num_samples(self) -> int:
        return int(len(self.actions))

    @property
    def start_state(self) -> np.ndarray:
        """[S] the state to reset to: ``initial_state`` if given, else ``states[0]``."""
        return self.states[0] if self.initial_state is None else self.initial_state


# ----------------------------------------------------------------------------------------------- writing


def _h5py_reason(e: BaseException) -> str:
    """The HDF5 library's own reason inside h5py's message: "Unable to ... (truncated file: eof = 9)" ->
    "truncated file: eof = 9"."""
    text = str(e.args[0] if isinstance(e, KeyError) and e.args else e)
    start, end = text.find("("), text.rfind(")")
    return text[start + 1 : end] if 0 <= start < end else text


def unreadable(path: PathLike, e: BaseException) -> DatasetError:
    """The DatasetError for an h5py failure to open or read ``path``: locked by a writer, not readable by this
    user, or (anything else h5py cannot parse) truncated or corrupt."""
    reason = _h5py_reason(e)
    if "unable to lock file" in str(e):
        return DatasetError(f"{path} is locked by another process (unable to lock file: another process is writing "
                            f"it); wait for that process to finish, or stop it, and try again")
    if getattr(e, "errno", None) == errno.EACCES or not os.access(path, os.R_OK):
        return DatasetError(f"{path} cannot be read: permission denied; make it readable (chmod u+r) or run as "
                            f"its owner")
    return DatasetError(f"{path} is truncated or corrupt (not an HDF5 file h5py can read: {reason}); regenerate "
                        f"it or restore it from a copy")


def _open(path: PathLike, mode: str = "r") -> h5py.File:
    """h5py.File with the user-fixable failures turned into DatasetError (:func:`unreadable`)."""
    path = Path(path)
    if mode != "w" and not path.is_file():
        raise DatasetError(f"dataset {path} not found; check the path or {_RECORD_HINT}")
    try:
        return h5py.File(path, mode)
    except OSError as e:
        if mode == "w":
            raise DatasetError(f"cannot create {path} ({_h5py_reason(e)}); check that its folder is writable and "
                               f"that no other process holds the file") from e
        raise unreadable(path, e) from e


def _demo_sort_key(name: str) -> tuple[int, int, str]:
    m = _DEMO_RE.fullmatch(name)
    return (0, int(m.group(1)), "") if m else (1, 0, name)


def _sorted_demos(data: h5py.Group) -> list[str]:
    return sorted((n for n in data if isinstance(data[n], h5py.Group)), key=_demo_sort_key)


def _from_h5(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _load_env_args(data: h5py.Group, where: PathLike) -> dict[str, Any]:
    if "env_args" not in data.attrs:
        raise DatasetError(
            f"{where}: 'data' has no 'env_args' attr, so the environment cannot be rebuilt; "
            "rewrite the dataset with write_dataset(..., env_args=...)"
        )
    try:
        env_args = json.loads(_from_h5(data.attrs["env_args"]))
    except (TypeError, ValueError) as e:
        raise DatasetError(
            f"{where}: data attr 'env_args' is not JSON ({e}); rewrite it as a JSON object"
        ) from e
    if not isinstance(env_args, dict):
        raise DatasetError(f"{where}: data attr 'env_args' is JSON but not an object; store a JSON dict")
    return env_args


def _data_group(f: h5py.File | h5py.Group, where: PathLike) -> h5py.Group:
    data = f.get("data")
    if not isinstance(data, h5py.Group):
        raise DatasetError(
            f"{where} has no 'data' group, so it is not a robomimic dataset; "
            f"write it with write_dataset or DatasetWriter, or {_RECORD_HINT}"
        )
    return data


def _write_masks(f: h5py.File, masks: Mapping[str, Iterable[str]], demo_names: Iterable[str]) -> None:
    """Store each ``mask/<name>`` (replacing an earlier one) as robomimic does: ``np.array(names, dtype="S")``."""
    known = set(demo_names)
    for mask, demos in masks.items():
        demos = list(demos)
        unknown = [d for d in demos if d not in known]
        if unknown:
            raise DatasetError(
                f"mask {mask!r} names demos {unknown[:5]} that are not in the dataset; "
                "masks hold names of written demos such as 'demo_0'"
            )
        if f"mask/{mask}" in f:
            del f[f"mask/{mask}"]
        width = max((len(d.encode()) for d in demos), default=1)
        f.create_dataset(f"mask/{mask}", data=np.array([d.encode() for d in demos], dtype=f"S{width}"))
