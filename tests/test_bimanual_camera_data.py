"""Two-arm files and cameras: states_to_obs adds to a low-dim two-arm file exactly the frames a two-arm run records
while its attempts run (each arm's wrist camera its own), and playback writes one frame per recorded state from
either arm's camera. Files are read back with h5py and imageio."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.envs.config import TaskConfig
from mgtorch.render import offscreen_available
from mgtorch.render.playback import playback
from mgtorch.render.states_to_obs import states_to_obs
from tests.image_files import datasets

OK, WHY = offscreen_available()
pytestmark = pytest.mark.skipif(not OK, reason=f"no offscreen GL here ({WHY})")
CAMERAS = ["agentview", "robot0_eye_in_hand", "robot1_eye_in_hand"]
SIZE = 24


def _generate(source: Path, out: Path, **kwargs) -> Path:
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        run_generation(GenerateConfig(task=TaskConfig("two_arm_lift_tray", "D0"), source=str(source), out=str(out),
                                      num_demos=2, progress=False, physical_validity=False, **kwargs))
    finally:
        torch.set_num_threads(threads)
    return out / "demo.hdf5"


@pytest.fixture(scope="module")
def runs(tray_source: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("two_arm_cameras")
    return {"lowdim": _generate(tray_source, root / "lowdim"),
            # frames rendered from the live scene at every step of every attempt, not from stored states
            "attempt": _generate(tray_source, root / "attempt", cameras=CAMERAS, camera_size=SIZE,
                                 camera_render="attempt")}


def test_states_to_obs_adds_to_a_two_arm_file_what_a_two_arm_camera_run_records(runs: dict[str, Path],
                                                                                 tmp_path: Path) -> None:
    out = states_to_obs(runs["lowdim"], tmp_path / "image.hdf5", CAMERAS, SIZE, progress=False)
    converted, recorded = datasets(out), datasets(runs["attempt"])
    assert converted.keys() == recorded.keys()
    assert all(np.array_equal(converted[k], recorded[k]) for k in recorded)
    with h5py.File(out, "r") as f, h5py.File(runs["attempt"], "r") as g:
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args == json.loads(g["data"].attrs["env_args"]) and env_args["type"] == "mgtorch_bimanual"
        T = f["data/demo_0"].attrs["num_samples"]
        frames = {c: f[f"data/demo_0/obs/{c}_image"][()] for c in CAMERAS}
    for c in CAMERAS:
        assert frames[c].shape == (T, SIZE, SIZE, 3) and frames[c].dtype == np.uint8 and frames[c][0].std() > 5
    # each arm's wrist camera rides on its own hand
    assert np.abs(frames["robot0_eye_in_hand"].astype(float) - frames["robot1_eye_in_hand"]).mean() > 1.0


@pytest.mark.parametrize("camera", ["robot0_eye_in_hand", "robot1_eye_in_hand"])
def test_playback_of_a_two_arm_file_writes_one_frame_per_state(runs: dict[str, Path], tmp_path: Path,
                                                               camera: str) -> None:
    import imageio.v2 as imageio

    with h5py.File(runs["lowdim"], "r") as f:
        T = int(f["data/demo_1"].attrs["num_samples"])
    video = tmp_path / "demo_1.mp4"
    assert playback(runs["lowdim"], video, ["demo_1"], camera=camera, width=64, height=48, progress=False) == T
    frames = [frame for frame in imageio.get_reader(video, format="FFMPEG")]  # list() asks len(): inf
    assert len(frames) == T and frames[0].shape == (48, 64, 3)
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0  # the hand moved: the view changed
