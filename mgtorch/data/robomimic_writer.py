"""Writing robomimic-layout HDF5 (layout: mgtorch/data/robomimic_format.py): `write_dataset` for a whole file,
`DatasetWriter` for appending demos one by one (atomic: a `.partial` file renamed on close; resumable; the
train/valid masks of mgtorch/data/split.py written on close).
"""

from __future__ import annotations

import functools
import json
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from mgtorch.data.images import ImageStorage, is_image, write_frames
from mgtorch.data.robomimic_format import (
    _DEMO_RE,
    _RESERVED_DATA_ATTRS,
    Episode,
    PathLike,
    _data_group,
    _from_h5,
    _load_env_args,
    _open,
    _sorted_demos,
    _write_masks,
)
from mgtorch.data.split import DEFAULT_SPLIT_SEED, DEFAULT_VALID_RATIO, check_valid_ratio, split_train_valid
from mgtorch.errors import DatasetError


def _as_float(value: Any) -> np.ndarray:
    arr = np.asarray(value)
    return arr if np.issubdtype(arr.dtype, np.floating) else arr.astype(np.float64)


def _check_episode(ep: Episode) -> int:
    """Return T after checking every per-step array has T rows, so nothing half-fits reaches the file."""
    T = ep.num_samples
    if T == 0:
        raise DatasetError("episode has no steps; drop empty episodes before writing them")
    if np.ndim(ep.states) != 2:
        raise DatasetError(
            f"episode states have shape {np.shape(ep.states)}; expected [T, S] flat MuJoCo states"
        )
    per_step: dict[str, Any] = {"states": ep.states, "rewards": ep.rewards, "dones": ep.dones}
    for prefix, tree in (("obs", ep.obs), ("next_obs", ep.next_obs), ("datagen_info", ep.datagen_info)):
        per_step.update({f"{prefix}/{key}": value for key, value in (tree or {}).items()})
    for name, value in per_step.items():
        length = np.shape(value)[0] if np.ndim(value) else None
        if length != T:
            raise DatasetError(
                f"episode array {name!r} has {length} steps but actions has {T}; "
                "every per-step array needs the same leading length T"
            )
    return T


def _write_array(group: h5py.Group, name: str, arr: np.ndarray, compression: str | None) -> None:
    # chunked filters need a non-empty, non-scalar shape
    kwargs = {"compression": compression} if compression and arr.ndim and arr.size else {}
    try:
        if not kwargs and arr.ndim and arr.dtype.kind in "biuf" and "/" not in name:
            _create_plain(group, name, arr)
        else:
            group.create_dataset(name, data=arr, **kwargs)  # h5py creates intermediate groups for "a/b"
    except (TypeError, ValueError) as e:
        raise DatasetError(f"cannot store {group.name}/{name} ({e}); use numeric or uint8 arrays") from e


def _create_plain(group: h5py.Group, name: str, arr: np.ndarray) -> None:
    """`group.create_dataset(name, data=arr)` for a numeric array without filters, through h5py's low-level
    calls: the same dataset (contiguous, no creation times, h5py's type for the dtype) for a third of the
    Python; a generated demo has about 30 of them."""
    arr = np.ascontiguousarray(arr)
    dset = h5py.h5d.create(group.id, name.encode(), _h5_type(arr.dtype), h5py.h5s.create_simple(arr.shape),
                           dcpl=_plain_dcpl())
    dset.write(h5py.h5s.ALL, h5py.h5s.ALL, arr)


# HDF5 copies a dataset's creation property list and type when it creates the dataset, so one of each serves every
# dataset (building them anew costs a fifth of a small dataset's creation)
@functools.cache
def _plain_dcpl() -> h5py.h5p.PropDCID:
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_obj_track_times(False)  # h5py's default
    return dcpl


@functools.cache
def _h5_type(dtype: np.dtype) -> h5py.h5t.TypeID:
    return h5py.h5t.py_create(dtype, logical=1)


def _write_tree(group: h5py.Group, name: str, arrays: Mapping[str, Any], compression: str | None,
                images: ImageStorage | None = None) -> None:
    sub = group.create_group(name)
    subgroups: dict[str, h5py.Group] = {}
    for key, value in arrays.items():
        if images is not None and is_image(key, arr := np.asarray(value)):
            write_frames(sub, key, arr, images)
            continue
        parent, _, leaf = key.rpartition("/")
        if parent and "/" not in parent:  # "object_poses/cubeA": one group per prefix, then the plain path
            if parent not in subgroups:
                subgroups[parent] = sub.require_group(parent)
            _write_array(subgroups[parent], leaf, np.asarray(value), compression)
        else:
            _write_array(sub, key, np.asarray(value), compression)


def _set_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    try:
        obj.attrs[key] = value
    except (TypeError, ValueError) as e:
        raise DatasetError(
            f"attribute {key!r} = {value!r} cannot be stored in HDF5 ({e}); "
            "use str, int, float, bool or a numeric array (json.dumps a dict first)"
        ) from e


def _write_demo(data: h5py.Group, name: str, ep: Episode, compression: str | None,
                images: ImageStorage | None = None) -> int:
    """images: how camera frames (`*_image` uint8 (T, H, W, C) observations) are stored; None: like the rest."""
    T = _check_episode(ep)
    g = data.create_group(name)
    _write_array(g, "actions", _as_float(ep.actions), compression)
    _write_array(g, "states", np.asarray(ep.states, dtype=np.float64), compression)
    _write_array(g, "rewards", _as_float(ep.rewards), compression)
    _write_array(g, "dones", np.asarray(ep.dones, dtype=np.int64), compression)
    _write_tree(g, "obs", ep.obs, compression, images)
    next_obs = ep.next_obs
    if next_obs is None:  # o_{t+1}, with the last observation repeated as robomimic's converters do
        next_obs = {k: np.concatenate([np.asarray(v)[1:], np.asarray(v)[-1:]]) for k, v in ep.obs.items()
                    if images is None or images.next_obs or not is_image(k, np.asarray(v))}
    _write_tree(g, "next_obs", next_obs, compression, images)
    if ep.datagen_info is not None:
        _write_tree(g, "datagen_info", ep.datagen_info, compression)
    if ep.initial_state is not None:
        _write_array(g, "initial_state", np.asarray(ep.initial_state, dtype=np.float64), None)
    for key, value in ep.attrs.items():
        if key != "num_samples":  # ours, and written last as the completion marker
            _set_attr(g, key, value)
    g.attrs["num_samples"] = T
    return T


def _dump_env_args(env_args: Mapping[str, Any]) -> str:
    try:
        return json.dumps(env_args)
    except TypeError as e:
        raise DatasetError(
            f"env_args must be JSON-serialisable ({e}); pass plain dicts, lists, str and numbers"
        ) from e


def _init_file(
    f: h5py.File, env_args: Mapping[str, Any], extra_attrs: Mapping[str, Any] | None
) -> h5py.Group:
    data = f.require_group("data")
    data.attrs["env_args"] = _dump_env_args(env_args)
    data.attrs["total"] = 0
    _set_extra_attrs(data, extra_attrs)
    return data


def _set_extra_attrs(data: h5py.Group, extra_attrs: Mapping[str, Any] | None) -> None:
    for key, value in (extra_attrs or {}).items():
        if key in _RESERVED_DATA_ATTRS:
            raise DatasetError(f"extra attr {key!r} is reserved by the robomimic layout; pick another name")
        _set_attr(data, key, value)


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def write_dataset(
    path: PathLike,
    episodes: Iterable[Episode],
    env_args: Mapping[str, Any],
    extra_attrs: Mapping[str, Any] | None = None,
    masks: Mapping[str, list[str]] | None = None,
    compression: str | None = None,
) -> Path:
    """Write episodes as ``data/demo_0, demo_1, ...`` atomically: ``path`` holds the old file or the new one.

    The file is built as ``<path>.tmp-<pid>`` beside ``path``, flushed and fsynced, then ``os.replace``d;
    on any failure (episodes may be a generator) the temporary file is removed and ``path`` is untouched.
    masks: name -> demo names (e.g. {"train": [...], "valid": [...]}, or
    ``split_train_valid([f"demo_{i}" for i in range(n)])`` for robomimic's split); none by default.
    compression: e.g. "gzip" (off: speed).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with _open(tmp, "w") as f:
            data = _init_file(f, env_args, extra_attrs)
            names: list[str] = []
            total = 0
            for i, ep in enumerate(episodes):
                names.append(f"demo_{i}")
                total += _write_demo(data, names[-1], ep, compression)
            data.attrs["total"] = total
            _write_masks(f, masks or {}, names)
            f.flush()
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


class DatasetWriter:
    """Append demos one at a time to ``<path>.partial``; ``close()`` renames it to ``path``.

    Each append writes ``num_samples`` last and then flushes, so the partial file holds every finished demo
    if the job dies. Camera frames are stored as ``images`` says (mgtorch/data/images.py; default: gzip, one
    chunk per frame, no ``next_obs`` copy). ``DatasetWriter(path, env_args, resume=True)`` reopens the partial
    file (else a copy of the finished ``path``, which stays intact until close), drops demos lacking
    ``num_samples`` and numbers on after the last demo. Leaving a ``with`` block through an exception keeps the
    partial file to resume.

    ``close()`` writes ``mask/train`` and ``mask/valid`` over every demo in the file (a resumed file's earlier
    demos included), split by :func:`mgtorch.data.split.split_train_valid` with ``valid_ratio`` and
    ``split_seed`` (defaults: 10% and seed 0, robomimic's ``split_train_val.py``); it keeps the caller's own
    masks instead if ``write_mask`` stored a "train" or "valid" mask, and writes none if ``valid_ratio`` is None.
    HDF5 is not journaled: a kill in the middle of a flush can still corrupt the file, which then fails to
    open with a DatasetError.
    """

    def __init__(
        self,
        path: PathLike,
        env_args: Mapping[str, Any],
        extra_attrs: Mapping[str, Any] | None = None,
        resume: bool = False,
        compression: str | None = None,
        valid_ratio: float | None = DEFAULT_VALID_RATIO,
        split_seed: int = DEFAULT_SPLIT_SEED,
        images: ImageStorage | None = None,
    ) -> None:
        self.path = Path(path)
        self._images = images or ImageStorage()
        # checked before any file is touched; a resumed file's old split is replaced on close
        self._valid_ratio = None if valid_ratio is None else check_valid_ratio(valid_ratio)
        self._split_seed = int(split_seed)
        self._own_split = False
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        self._compression = compression
        self.path.parent.mkdir(parents=True, exist_ok=True)
        copied = resume and not self.partial_path.exists() and self.path.exists()
        if copied:
            shutil.copyfile(self.path, self.partial_path)
        if resume and self.partial_path.exists():
            try:
                self._file, self._data = self._reopen(env_args, extra_attrs)
            except BaseException:
                if copied:  # our own copy of the finished file is no crash record worth keeping
                    self.partial_path.unlink(missing_ok=True)
                raise
        else:
            self._file = _open(self.partial_path, "w")
            self._data = _init_file(self._file, env_args, extra_attrs)
        self._names = _sorted_demos(self._data)
        indices = [int(m.group(1)) for n in self._names if (m := _DEMO_RE.fullmatch(n))]
        self._next = max(indices, default=-1) + 1
        self._total = sum(int(self._data[n].attrs["num_samples"]) for n in self._names)
        self._data.attrs["total"] = self._total
        self._file.flush()

    def _reopen(
        self, env_args: Mapping[str, Any], extra_attrs: Mapping[str, Any] | None
    ) -> tuple[h5py.File, h5py.Group]:
        f = _open(self.partial_path, "a")
        try:
            data = _data_group(f, self.partial_path)
            wanted = _dump_env_args(env_args)
            if "env_args" in data.attrs and _load_env_args(data, self.partial_path) != json.loads(wanted):
                raise DatasetError(
                    f"{self.partial_path} was written with different env_args; "
                    "resume with the same config or write to a new path"
                )
            data.attrs["env_args"] = wanted
            for key, value in (extra_attrs or {}).items():
                if key in data.attrs and not np.array_equal(np.asarray(_from_h5(data.attrs[key])), np.asarray(value)):
                    raise DatasetError(
                        f"{self.partial_path} was written with {key}={_from_h5(data.attrs[key])!r}, not {value!r}; "
                        "resume with the same settings or write to a new path"
                    )
            _set_extra_attrs(data, extra_attrs)
            for name in list(data):
                if isinstance(data[name], h5py.Group) and "num_samples" not in data[name].attrs:
                    del data[name]  # cut short by a crash: the job generates it again
        except BaseException:
            f.close()
            raise
        return f, data

    @property
    def num_demos(self) -> int:
        return len(self._names)

    @property
    def demo_names(self) -> list[str]:
        return list(self._names)

    @property
    def closed(self) -> bool:
        return not self._file.id.valid

    def _check_open(self) -> None:
        if self.closed:
            raise DatasetError(f"DatasetWriter for {self.path} is closed; open a new one with resume=True")

    def append(self, ep: Episode) -> str:
        """Write one demo, flush, and return its name (``demo_<i>``)."""
        self._check_open()
        name = f"demo_{self._next}"
        try:
            T = _write_demo(self._data, name, ep, self._compression, self._images)
        except BaseException:
            if name in self._data:  # keep the file free of half-written demos
                del self._data[name]
            raise
        self._next += 1
        self._names.append(name)
        self._total += T
        self._data.attrs["total"] = self._total
        self._file.flush()
        return name

    def write_mask(self, name: str, demos: Iterable[str]) -> None:
        """Store ``mask/<name>`` (replacing an earlier one) over demos already appended; a "train" or "valid"
        mask replaces the split that ``close()`` would write."""
        self._check_open()
        _write_masks(self._file, {name: demos}, self._names)
        self._own_split = self._own_split or name in ("train", "valid")
        self._file.flush()

    def flush(self) -> None:
        self._check_open()
        self._file.flush()

    def close(self) -> Path:
        """Finalise ``total`` and the train/valid masks, then move the partial file to ``path``. Closing twice
        is a no-op."""
        if not self.closed:
            self._data.attrs["total"] = self._total
            if self._valid_ratio is not None and not self._own_split:
                _write_masks(self._file, split_train_valid(self._names, self._valid_ratio, self._split_seed),
                             self._names)
            self._file.flush()
            self._file.close()
            _fsync(self.partial_path)
            os.replace(self.partial_path, self.path)
        return self.path

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        elif not self.closed:
            self._file.close()  # keep <path>.partial for resume=True


# ----------------------------------------------------------------------------------------------- reading
