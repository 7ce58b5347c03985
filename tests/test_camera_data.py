"""Camera observations in files: generation with cameras (rendered from the kept demos' states, or at every step
of every attempt, in one process or two) writes the same uint8 (T, H, W, 3) frames, chunked per frame and
compressed, beside low-dim data equal to a low-dim run's; a resumed run writes what a straight one does;
states_to_obs adds to a low-dim file exactly the frames a camera run records; playback writes an MP4 with one
frame per recorded state. Files are read back with h5py and imageio."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import ConfigError, DatasetError
from mgtorch.render import offscreen_available
from mgtorch.render.playback import playback
from mgtorch.render.states_to_obs import states_to_obs
from tests.image_files import datasets

OK, WHY = offscreen_available()
pytestmark = pytest.mark.skipif(not OK, reason=f"no offscreen GL here ({WHY})")
CAMERAS = ["agentview", "robot0_eye_in_hand"]
SIZE = 24
KEYS = [f"{c}_image" for c in CAMERAS]


def _generate(source: Path, out: Path, **kwargs) -> Path:
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        run_generation(GenerateConfig(task=TaskConfig("stack", "D0"), source=str(source), out=str(out),
                                      progress=False, physical_validity=False, **({"num_demos": 2} | kwargs)))
    finally:
        torch.set_num_threads(threads)
    return out / "demo.hdf5"


@pytest.fixture(scope="module")
def runs(stack_source: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cameras")
    cams = {"cameras": CAMERAS, "camera_size": SIZE}
    return {
        "lowdim": _generate(stack_source, root / "lowdim"),
        "kept": _generate(stack_source, root / "kept", workers=2, **cams),
        "attempt": _generate(stack_source, root / "attempt", camera_render="attempt", image_compression="lzf",
                             **cams),
    }


def test_camera_run_writes_chunked_uint8_frames(runs: dict[str, Path]) -> None:
    with h5py.File(runs["kept"], "r") as f:
        env_kwargs = json.loads(f["data"].attrs["env_args"])["env_kwargs"]
        assert env_kwargs["cameras"] == CAMERAS and env_kwargs["camera_size"] == SIZE
        for name in ("demo_0", "demo_1"):
            T = f[f"data/{name}"].attrs["num_samples"]
            for key in KEYS:
                ds = f[f"data/{name}/obs/{key}"]
                assert ds.shape == (T, SIZE, SIZE, 3) and ds.dtype == np.uint8
                assert ds.chunks == (1, SIZE, SIZE, 3) and ds.compression == "gzip"
                assert f"data/{name}/next_obs/{key}" not in f  # not stored twice by default
                assert ds[0].std() > 5 and not np.array_equal(ds[0], ds[T - 1])  # a scene, and it moved
    with h5py.File(runs["attempt"], "r") as f:
        assert f["data/demo_0/obs/agentview_image"].compression == "lzf"


def test_render_modes_and_workers_write_the_same_data_and_lowdim_is_unchanged(runs: dict[str, Path]) -> None:
    kept, attempt, lowdim = (datasets(runs[k]) for k in ("kept", "attempt", "lowdim"))
    assert kept.keys() == attempt.keys()
    assert all(np.array_equal(kept[k], attempt[k]) for k in kept)
    images = {k for k in kept if k.endswith("_image")}
    assert len(images) == 4 and set(kept) - images == set(lowdim)
    assert all(np.array_equal(kept[k], lowdim[k]) for k in lowdim)  # bit-identical low-dim data


def test_resumed_camera_run_equals_a_straight_one(stack_source: Path, runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    cams = {"cameras": CAMERAS, "camera_size": SIZE}
    _generate(stack_source, out, num_demos=1, **cams)
    resumed = datasets(_generate(stack_source, out, resume=True, **cams))
    straight = datasets(runs["kept"])
    assert resumed.keys() == straight.keys() and all(np.array_equal(resumed[k], straight[k]) for k in straight)
    with pytest.raises(DatasetError, match="different env_args"):  # other cameras: not the same file
        _generate(stack_source, out, resume=True, num_demos=3, cameras=["agentview"], camera_size=SIZE)


def test_states_to_obs_adds_what_a_camera_run_records(runs: dict[str, Path], tmp_path: Path) -> None:
    src = runs["lowdim"]
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    out = states_to_obs(src, tmp_path / "image.hdf5", CAMERAS, SIZE, progress=False)
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest  # the source is only read
    assert not list(tmp_path.glob("*.partial"))
    converted, recorded = datasets(out), datasets(runs["kept"])
    assert converted.keys() == recorded.keys()
    assert all(np.array_equal(converted[k], recorded[k]) for k in recorded)
    with h5py.File(out, "r") as f, h5py.File(runs["kept"], "r") as g:
        assert json.loads(f["data"].attrs["env_args"]) == json.loads(g["data"].attrs["env_args"])
    with pytest.raises(ConfigError, match="never overwritten"):
        states_to_obs(src, src, CAMERAS, SIZE, progress=False)
    with pytest.raises(ConfigError, match="exists"):
        states_to_obs(src, out, CAMERAS, SIZE, progress=False)


def test_playback_writes_one_frame_per_state(runs: dict[str, Path], tmp_path: Path) -> None:
    import imageio.v2 as imageio

    with h5py.File(runs["lowdim"], "r") as f:
        T = int(f["data/demo_1"].attrs["num_samples"])
    video = tmp_path / "demo_1.mp4"
    assert playback(runs["lowdim"], video, ["demo_1"], camera="robot0_eye_in_hand", width=64, height=48,
                    progress=False) == T
    frames = [frame for frame in imageio.get_reader(video, format="FFMPEG")]  # list() asks len(): inf
    assert len(frames) == T and frames[0].shape == (48, 64, 3)
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0
