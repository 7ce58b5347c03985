"""Reading and validating robomimic-layout HDF5 (layout: mgtorch/data/robomimic_format.py)."""

from __future__ import annotations

from collections.abc import Collection, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mgtorch.data.robomimic_format import (
    _RECORD_HINT,
    _RESERVED_DATA_ATTRS,
    Episode,
    PathLike,
    _data_group,
    _from_h5,
    _load_env_args,
    _sorted_demos,
    unreadable,
)
from mgtorch.errors import DatasetError, MGTorchError

# ----------------------------------------------------------------------------------------------- opening


@contextmanager
def open_for_reading(path: PathLike) -> Iterator[h5py.File]:
    """``h5py.File(path, "r")``; a missing, locked, unreadable, truncated or corrupt file raises DatasetError
    (:func:`unreadable`), whether h5py notices on opening or while reading inside the block."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset {path} not found; check the path or {_RECORD_HINT}")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise unreadable(path, e) from e
    with f:
        try:
            yield f
        # h5py raises OSError reading a damaged dataset and KeyError opening a damaged group or link
        except (OSError, KeyError) as e:
            if isinstance(e, MGTorchError):  # UnknownNameError is a KeyError and says what it means
                raise
            raise unreadable(path, e) from e


# ----------------------------------------------------------------------------------------------- checks


def first_nonfinite_step(arr: np.ndarray) -> int | None:
    """The first index t of ``arr [T, ...]`` where ``arr[t]`` holds a NaN or inf; None when all is finite."""
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fc":  # integers and booleans are always finite
        return None
    bad = ~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else None


def check_finite(arr: np.ndarray, where: str, fix: str) -> None:
    """Raise DatasetError "<where> is not finite at step t (nan); <fix>" unless ``arr [T, ...]`` is all finite.

    where: file, demo and key, e.g. "src.hdf5:demo_3 datagen_info/target_pose"."""
    t = first_nonfinite_step(arr)
    if t is not None:
        values = np.asarray(arr[t]).reshape(-1)
        bad = values[~np.isfinite(values)][0]
        raise DatasetError(f"{where} is not finite at step {t} ({bad}); {fix}")


def _datasets(group: h5py.Group) -> dict[str, h5py.Dataset]:
    """Every dataset below group, keyed by its path relative to group ("object_poses/cubeA")."""
    out: dict[str, h5py.Dataset] = {}
    group.visititems(lambda name, obj: out.__setitem__(name, obj) if isinstance(obj, h5py.Dataset) else None)
    return out


def _read_tree(group: h5py.Group, keys: Collection[str] | None = None) -> dict[str, np.ndarray]:
    """Every dataset below ``group``, or those of them named in ``keys``."""
    return {name: ds[()] for name, ds in _datasets(group).items() if keys is None or name in keys}


def _validate_demo(g: h5py.Group, where: str) -> None:
    if "num_samples" not in g.attrs:
        raise DatasetError(
            f"{where} has no 'num_samples' attr (it was cut short while being written); reopen the job with "
            "DatasetWriter(path, env_args, resume=True) to drop it, or regenerate the dataset"
        )
    for key in ("actions", "states", "obs"):
        if key not in g:
            raise DatasetError(f"{where} lacks '{key}'; the demo is incomplete, regenerate the dataset")
    if not isinstance(g["obs"], h5py.Group):
        raise DatasetError(f"{where}/obs is not a group of per-key arrays; regenerate the dataset")
    T = int(g.attrs["num_samples"])
    for name, arr in _datasets(g).items():
        length = arr.shape[0] if arr.shape else None
        if name != "initial_state" and length != T:
            raise DatasetError(
                f"{where}/{name} has {length} steps but num_samples is {T}; "
                "the file is inconsistent, regenerate this demo"
            )


def validate_dataset(path: PathLike) -> None:
    """Raise DatasetError, naming the problem and the fix, unless ``path`` is a well-formed dataset (its layout:
    the values are checked where they are used, e.g. :func:`mgtorch.datagen.source.load_source_demos`)."""
    with open_for_reading(path) as f:
        data = _data_group(f, path)
        _load_env_args(data, path)
        names = _sorted_demos(data)
        if not names:
            raise DatasetError(f"{path} holds no demos under 'data'; {_RECORD_HINT}")
        for name in names:
            _validate_demo(data[name], f"{path}:{data[name].name}")
        known = set(names)
        for mask, demos in _read_masks(f).items():
            if unknown := [d for d in demos if d not in known]:
                raise DatasetError(
                    f"{path}: mask {mask!r} names missing demos {unknown[:5]}; rewrite the masks"
                )


def _read_demo(data: h5py.Group, name: str, where: PathLike, obs_keys: Collection[str] | None = None,
               next_obs: bool = True) -> Episode:
    if name not in data:
        raise DatasetError(f"{where} has no demo {name!r}; available: {_sorted_demos(data)[:5]} ...")
    g = data[name]
    actions = g["actions"][()]
    T = int(g.attrs.get("num_samples", len(actions)))
    return Episode(
        actions=actions,
        states=g["states"][()],
        obs=_read_tree(g["obs"], obs_keys),
        # robomimic always stores these; files from elsewhere may not, and training ignores them
        rewards=g["rewards"][()] if "rewards" in g else np.zeros(T),
        dones=g["dones"][()] if "dones" in g else np.zeros(T, dtype=np.int64),
        datagen_info=_read_tree(g["datagen_info"]) if "datagen_info" in g else None,
        next_obs=_read_tree(g["next_obs"], obs_keys) if "next_obs" in g and next_obs else None,
        attrs={k: _from_h5(v) for k, v in g.attrs.items() if k != "num_samples"},
        initial_state=g["initial_state"][()] if "initial_state" in g else None,
    )


def read_episode(path_or_file: PathLike | h5py.File, name: str) -> Episode:
    """Read one demo (e.g. ``"demo_3"``) from a path or an open h5py file."""
    if isinstance(path_or_file, h5py.Group):
        return _read_demo(_data_group(path_or_file, path_or_file.filename), name, path_or_file.filename)
    with open_for_reading(path_or_file) as f:
        return _read_demo(_data_group(f, path_or_file), name, path_or_file)


def read_dataset(path: PathLike, obs_keys: Collection[str] | None = None, next_obs: bool = True
                 ) -> tuple[list[Episode], dict[str, Any], dict[str, Any]]:
    """Validate, then return (episodes in demo order, env_args, data attrs other than total/env_args).

    ``obs_keys``: read only these keys of ``obs`` and ``next_obs`` (None: all), e.g. to leave a file's camera
    frames on disk; ``next_obs=False`` leaves ``next_obs`` out (``Episode.next_obs`` is None)."""
    validate_dataset(path)
    with open_for_reading(path) as f:
        data = f["data"]
        episodes = [_read_demo(data, name, path, obs_keys, next_obs) for name in _sorted_demos(data)]
        attrs = {k: _from_h5(v) for k, v in data.attrs.items() if k not in _RESERVED_DATA_ATTRS}
        return episodes, _load_env_args(data, path), attrs


def read_env_args(path: PathLike) -> dict[str, Any]:
    """The file's ``env_args`` record (the environment its demos were recorded in), without reading the demos."""
    with open_for_reading(path) as f:
        return _load_env_args(_data_group(f, path), path)


def list_demos(path: PathLike) -> list[str]:
    """Demo names in numeric order (demo_2 before demo_10)."""
    with open_for_reading(path) as f:
        return _sorted_demos(_data_group(f, path))


def _read_masks(f: h5py.File) -> dict[str, list[str]]:
    masks = f.get("mask")
    if not isinstance(masks, h5py.Group):
        return {}
    return {
        name: [x.decode() for x in masks[name][:]] for name in masks if isinstance(masks[name], h5py.Dataset)
    }


def read_masks(path: PathLike) -> dict[str, list[str]]:
    """mask name -> demo names; {} when the file has no masks."""
    with open_for_reading(path) as f:
        return _read_masks(f)
