"""Test files with camera observations: a recorded low-dim file, cut short, plus the frames states_to_obs renders
from its recorded states."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from mgtorch.render.states_to_obs import states_to_obs

CAMERAS = ("agentview", "robot0_eye_in_hand")


def with_camera_frames(src: Path, dst: Path, cameras: Sequence[str] = CAMERAS, size: int = 32,
                       demos: int | None = None, steps: int | None = None) -> Path:
    """``dst``: ``src``'s first ``demos`` demos (default all), each cut to its first ``steps`` steps, with
    ``obs/<camera>_image`` uint8 [T, size, size, 3] for each camera (``python -m mgtorch.render.states_to_obs``)."""
    cut = dst.with_name(dst.stem + "_lowdim.hdf5")
    shutil.copyfile(src, cut)
    with h5py.File(cut, "r+") as f:
        data = f["data"]
        names = sorted(data, key=lambda n: int(n.split("_")[1]))
        for name in names[demos:] if demos is not None else []:
            del data[name]
        if "mask" in f:
            del f["mask"]
        for name in names[:demos]:
            if steps is not None:
                _cut(data[name], steps)
        data.attrs["total"] = int(sum(data[n]["actions"].shape[0] for n in data))
    return states_to_obs(cut, dst, list(cameras), size, progress=False)


def _cut(demo: h5py.Group, steps: int) -> None:
    """Keep the first ``steps`` steps of every per-step dataset of ``demo``."""
    length = int(demo.attrs["num_samples"])
    per_step: list[str] = []
    demo.visititems(lambda name, obj: per_step.append(name)
                    if isinstance(obj, h5py.Dataset) and obj.shape[:1] == (length,) else None)
    for name in per_step:
        values = demo[name][:steps]
        del demo[name]
        demo.create_dataset(name, data=values)
    demo.attrs["num_samples"] = min(steps, length)


def datasets(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file, by its path in the file, read whole."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out
