"""Windows with camera frames: a file's uint8 images read once into memory, batches gathered in one indexing op.

The frames of every demo of the split are read from HDF5 once, straight into one ``[N_steps, H, W, 3]`` uint8
array per camera (``read_direct``, no second copy), after checking that they fit ``memory_gb``. A batch is then
one gather per camera by row index (:meth:`ImageSequenceDataset.batch`): no HDF5 access, no per-sample Python
on the training path. Frames stay uint8 until the policy crops them and converts the crop to float
(``models/vision.py``), so a batch moved to a GPU is a quarter of its float size.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from tqdm import tqdm

from mgtorch.data.robomimic_io import open_for_reading
from mgtorch.errors import DatasetError
from mgtorch.training.dataset import SequenceDataset, file_obs_keys

DEFAULT_IMAGE_MEMORY_GB = 8.0


def states_to_obs_command(path: str | os.PathLike[str], cameras: Sequence[str], size: int = 84) -> str:
    """The command that adds ``cameras`` to a low-dim file by replaying its recorded states."""
    out = Path(path).with_name(Path(path).stem + "_images.hdf5")
    return (f"python -m mgtorch.render.states_to_obs {path} {out} --cameras {' '.join(cameras)} --size {size}")


def image_keys(cameras: Sequence[str]) -> list[str]:
    return [f"{camera}_image" for camera in cameras]


class ImageSequenceDataset(SequenceDataset):
    """:class:`SequenceDataset` windows plus ``"<camera>_image": uint8 [image_steps, H, W, 3]`` per camera: the
    frames of the window's first ``image_steps`` steps (what the policy encodes: BC-RNN all ``seq_len``, Diffusion
    Policy its ``n_obs_steps``). Every camera's frames must be square and of one size (``image_size``).

    Raises DatasetError naming the keys found and the ``states_to_obs`` command when a camera is missing, and the
    size and the budget when the split's frames exceed ``memory_gb`` gigabytes (10^9 bytes).
    """

    def __init__(self, path: str | os.PathLike[str], cameras: Sequence[str], image_steps: int,
                 memory_gb: float = DEFAULT_IMAGE_MEMORY_GB, progress: bool = False, **windows: object) -> None:
        self.cameras = tuple(cameras)
        self.image_steps = int(image_steps)
        path = Path(path)
        self.image_size = _check_cameras(path, self.cameras)
        super().__init__(path, **windows)  # type: ignore[arg-type]
        if not 1 <= self.image_steps <= self.seq_len:
            raise DatasetError(f"image_steps must lie in [1, seq_len={self.seq_len}], got {self.image_steps}")
        total = int(sum(len(a) for a in self.actions))
        self.frame_bytes = need = total * self.image_size**2 * 3 * len(self.cameras)
        if need > memory_gb * 1e9:
            split = windows.get("split", "train")
            raise DatasetError(
                f"the {split} demos' frames of {path} ({len(self.cameras)} camera(s), {total} steps at "
                f"{self.image_size} x {self.image_size}) take {need / 1e9:.2f} GB as uint8, over the "
                f"{memory_gb:.2f} GB left of data.image_memory_gb; raise it (the frames are held in memory), or "
                f"train on smaller frames (states_to_obs --size) or fewer cameras (++policy.overrides.cameras=[...])")
        self.frames: dict[str, torch.Tensor] = {}
        shape = (self.image_size, self.image_size, 3)
        with open_for_reading(path) as f:
            for key in image_keys(self.cameras):
                frames = np.empty((total, *shape), dtype=np.uint8)
                for name, start, length in tqdm(list(zip(self.demo_names, self.starts, self._lengths, strict=True)),
                                                desc=f"reading {key}", unit="demo", leave=False, disable=not progress):
                    ds = f[f"data/{name}/obs/{key}"]
                    _check_frames(ds, f"{path}:{name} obs/{key}", int(length), shape)
                    ds.read_direct(frames, dest_sel=np.s_[start : start + length])
                self.frames[key] = torch.from_numpy(frames)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.batch([i]).items()}

    def batch(self, indices: Sequence[int]) -> dict[str, torch.Tensor]:
        """:meth:`SequenceDataset.batch` plus ``"<camera>_image": uint8 [B, image_steps, H, W, 3]``."""
        out = super().batch(indices)
        rows = self.rows(indices, self.image_steps)
        return out | {key: frames[rows] for key, frames in self.frames.items()}


def _check_cameras(path: Path, cameras: Sequence[str]) -> int:
    """The frame side shared by ``cameras`` in ``path``'s first demo; DatasetError if one is missing or odd."""
    if not path.is_file():
        return 0  # SequenceDataset says what to do about a missing file
    with open_for_reading(path) as f:
        demos = sorted(f.get("data", {}), key=lambda n: (len(n), n))
        group = f.get(f"data/{demos[0]}/obs") if demos else None
        if not isinstance(group, h5py.Group):
            return 0  # the layout's errors are SequenceDataset's
        missing = [k for k in image_keys(cameras) if k not in group]
        if missing:
            raise DatasetError(f"{path} has no camera observation(s) {missing} (obs keys found: {sorted(group)}); "
                               f"add them with `{states_to_obs_command(path, cameras)}` and train on that file")
        sizes = {k: group[k].shape[1:] for k in image_keys(cameras)}
    side = {s[0] for s in sizes.values()}
    if any(len(s) != 3 or s[0] != s[1] or s[2] != 3 for s in sizes.values()) or len(side) != 1:
        raise DatasetError(f"{path}: the cameras' frames must be square [H, H, 3] and of one size, got {sizes}; "
                           f"re-render them with states_to_obs --size N")
    return int(side.pop())


def _check_frames(ds: h5py.Dataset, where: str, length: int, shape: tuple[int, int, int]) -> None:
    if ds.dtype != np.uint8 or ds.shape != (length, *shape):
        raise DatasetError(f"{where} is {ds.dtype} {list(ds.shape)}, expected uint8 {[length, *shape]} (one frame "
                           f"per step, as every camera of the first demo); re-render it with states_to_obs")


def policy_dataset(path: str | os.PathLike[str], pcfg: Any, split: str, memory_gb: float = DEFAULT_IMAGE_MEMORY_GB,
                   progress: bool = False) -> SequenceDataset:
    """The windows policy config ``pcfg`` trains on: its window, action space and obs keys (none: the file's
    task's), and for an image policy (a config with ``cameras``) its cameras' frames and by default the task's
    proprioception (``Task.proprio_keys``, both arms' on a two-arm task)."""
    windows = {"seq_len": pcfg.seq_len, "pad_before": pcfg.pad_before, "pad_after": pcfg.pad_after,
               "action_space": pcfg.action_space, "obs_keys": getattr(pcfg, "obs_keys", ()) or None,
               "split": split}
    cameras = getattr(pcfg, "cameras", ())
    if not cameras:
        return SequenceDataset(path, **windows)
    windows["obs_keys"] = windows["obs_keys"] or file_obs_keys(path, proprio=True)
    return ImageSequenceDataset(path, cameras, pcfg.n_obs_steps, memory_gb, progress, **windows)


def with_image_size(pcfg: Any, dataset: SequenceDataset) -> Any:
    """``pcfg`` with ``image_size`` set to the dataset's frames where it is 0; an image size that differs from the
    file's is a DatasetError. Configs without cameras come back as they are."""
    if not isinstance(dataset, ImageSequenceDataset):
        return pcfg
    if pcfg.image_size == 0:
        return dataclasses.replace(pcfg, image_size=dataset.image_size)
    if pcfg.image_size != dataset.image_size:
        raise DatasetError(f"image_size={pcfg.image_size} but {dataset.path}'s frames are {dataset.image_size} x "
                           f"{dataset.image_size}; leave image_size at 0 (the file's) or re-render the file at "
                           f"that size (states_to_obs --size {pcfg.image_size})")
    return pcfg
