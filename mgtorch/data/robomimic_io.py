"""robomimic-layout HDF5 datasets: the Episode record, atomic and resumable writers, validating readers.

Layout (what robomimic's ``SequenceDataset`` reads, plus MimicGen's ``datagen_info``)::

    data                        attrs: total (sum of num_samples), env_args (JSON string), extra attrs
    data/demo_<i>               attrs: num_samples = T, the episode's attrs
        actions     [T, A]      states  [T, S] float64, flat MuJoCo state at the start of each step
        rewards     [T]         dones   [T] int64
        obs/<key>   [T, ...]    next_obs/<key> [T, ...]
        datagen_info/<key>      [T, ...]; a "/" in a key nests groups ("object_poses/cubeA" [T, 4, 4])
        initial_state [S]       only when the episode carries one (else states[0] is the initial state)
    mask/<name>                 demo names as fixed-length bytes, e.g. mask/train, mask/valid

``num_samples`` is the last thing written into a demo group: it marks the demo as complete, which is how
a resumed :class:`DatasetWriter` tells a finished demo from one that a crash cut short.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from mgtorch.errors import DatasetError

PathLike = str | os.PathLike[str]

_DEMO_RE = re.compile(r"demo_(\d+)")
_RESERVED_DATA_ATTRS = ("total", "env_args")
_RECORD_HINT = "record source demos first (see README)"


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
        group.create_dataset(name, data=arr, **kwargs)  # h5py creates intermediate groups for "a/b"
    except (TypeError, ValueError) as e:
        raise DatasetError(f"cannot store {group.name}/{name} ({e}); use numeric or uint8 arrays") from e


def _write_tree(group: h5py.Group, name: str, arrays: Mapping[str, Any], compression: str | None) -> None:
    sub = group.create_group(name)
    for key, value in arrays.items():
        _write_array(sub, key, np.asarray(value), compression)


def _set_attr(obj: h5py.HLObject, key: str, value: Any) -> None:
    try:
        obj.attrs[key] = value
    except (TypeError, ValueError) as e:
        raise DatasetError(
            f"attribute {key!r} = {value!r} cannot be stored in HDF5 ({e}); "
            "use str, int, float, bool or a numeric array (json.dumps a dict first)"
        ) from e


def _write_demo(data: h5py.Group, name: str, ep: Episode, compression: str | None) -> int:
    T = _check_episode(ep)
    g = data.create_group(name)
    _write_array(g, "actions", _as_float(ep.actions), compression)
    _write_array(g, "states", np.asarray(ep.states, dtype=np.float64), compression)
    _write_array(g, "rewards", _as_float(ep.rewards), compression)
    _write_array(g, "dones", np.asarray(ep.dones, dtype=np.int64), compression)
    _write_tree(g, "obs", ep.obs, compression)
    next_obs = ep.next_obs
    if next_obs is None:  # o_{t+1}, with the last observation repeated as robomimic's converters do
        next_obs = {k: np.concatenate([np.asarray(v)[1:], np.asarray(v)[-1:]]) for k, v in ep.obs.items()}
    _write_tree(g, "next_obs", next_obs, compression)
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


def _write_masks(f: h5py.File, masks: Mapping[str, Iterable[str]], demo_names: Iterable[str]) -> None:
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


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def _open(path: PathLike, mode: str = "r") -> h5py.File:
    """h5py.File with the user-fixable failures turned into DatasetError."""
    path = Path(path)
    if mode != "w":
        if not path.is_file():
            raise DatasetError(f"dataset {path} not found; check the path or {_RECORD_HINT}")
        if not h5py.is_hdf5(path):
            raise DatasetError(
                f"{path} is not an HDF5 file (wrong path, or a crash left it truncated); "
                "point to a robomimic .hdf5 dataset or regenerate it"
            )
    try:
        return h5py.File(path, mode)
    except OSError as e:
        raise DatasetError(
            f"cannot open {path} ({e}); check permissions and that no other process holds it"
        ) from e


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
    masks: name -> demo names (e.g. {"train": [...], "valid": [...]}); compression: e.g. "gzip" (off: speed).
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
    if the job dies. ``DatasetWriter(path, env_args, resume=True)`` reopens the partial file (else a copy of
    the finished ``path``, which stays intact until close), drops demos lacking ``num_samples`` and numbers
    on after the last demo. Leaving a ``with`` block through an exception keeps the partial file to resume.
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
    ) -> None:
        self.path = Path(path)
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
            T = _write_demo(self._data, name, ep, self._compression)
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
        """Store ``mask/<name>`` (replacing an earlier one) over demos already appended."""
        self._check_open()
        _write_masks(self._file, {name: demos}, self._names)
        self._file.flush()

    def flush(self) -> None:
        self._check_open()
        self._file.flush()

    def close(self) -> Path:
        """Finalise ``total``, then move the partial file to ``path``. Closing twice is a no-op."""
        if not self.closed:
            self._data.attrs["total"] = self._total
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


def _datasets(group: h5py.Group) -> dict[str, h5py.Dataset]:
    """Every dataset below group, keyed by its path relative to group ("object_poses/cubeA")."""
    out: dict[str, h5py.Dataset] = {}
    group.visititems(lambda name, obj: out.__setitem__(name, obj) if isinstance(obj, h5py.Dataset) else None)
    return out


def _read_tree(group: h5py.Group) -> dict[str, np.ndarray]:
    return {name: ds[()] for name, ds in _datasets(group).items()}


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
    """Raise DatasetError, naming the problem and the fix, unless ``path`` is a well-formed dataset."""
    with _open(path) as f:
        try:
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
        except (OSError, KeyError) as e:  # h5py's reading errors on a damaged file
            raise DatasetError(f"cannot read {path} ({e}); the file looks damaged, regenerate it") from e


def _read_demo(data: h5py.Group, name: str, where: PathLike) -> Episode:
    if name not in data:
        raise DatasetError(f"{where} has no demo {name!r}; available: {_sorted_demos(data)[:5]} ...")
    g = data[name]
    actions = g["actions"][()]
    T = int(g.attrs.get("num_samples", len(actions)))
    return Episode(
        actions=actions,
        states=g["states"][()],
        obs=_read_tree(g["obs"]),
        # robomimic always stores these; files from elsewhere may not, and training ignores them
        rewards=g["rewards"][()] if "rewards" in g else np.zeros(T),
        dones=g["dones"][()] if "dones" in g else np.zeros(T, dtype=np.int64),
        datagen_info=_read_tree(g["datagen_info"]) if "datagen_info" in g else None,
        next_obs=_read_tree(g["next_obs"]) if "next_obs" in g else None,
        attrs={k: _from_h5(v) for k, v in g.attrs.items() if k != "num_samples"},
        initial_state=g["initial_state"][()] if "initial_state" in g else None,
    )


def read_episode(path_or_file: PathLike | h5py.File, name: str) -> Episode:
    """Read one demo (e.g. ``"demo_3"``) from a path or an open h5py file."""
    if isinstance(path_or_file, h5py.Group):
        return _read_demo(_data_group(path_or_file, path_or_file.filename), name, path_or_file.filename)
    with _open(path_or_file) as f:
        return _read_demo(_data_group(f, path_or_file), name, path_or_file)


def read_dataset(path: PathLike) -> tuple[list[Episode], dict[str, Any], dict[str, Any]]:
    """Validate, then return (episodes in demo order, env_args, data attrs other than total/env_args)."""
    validate_dataset(path)
    with _open(path) as f:
        data = f["data"]
        episodes = [_read_demo(data, name, path) for name in _sorted_demos(data)]
        attrs = {k: _from_h5(v) for k, v in data.attrs.items() if k not in _RESERVED_DATA_ATTRS}
        return episodes, _load_env_args(data, path), attrs


def list_demos(path: PathLike) -> list[str]:
    """Demo names in numeric order (demo_2 before demo_10)."""
    with _open(path) as f:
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
    with _open(path) as f:
        return _read_masks(f)
