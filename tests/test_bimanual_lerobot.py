"""The LeRobotDataset export of two-arm files (mgtorch/data/to_lerobot.py): a file the two-arm generator wrote, read
back by lerobot 0.4.4's own LeRobotDataset, holds every frame of the HDF5 file (both arms' state, the 14-D action,
the task's instruction) and, where the file has camera frames, those frames. Without lerobot the module is skipped."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.data.robomimic_io import list_demos
from mgtorch.data.to_lerobot import export_lerobot
from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.envs.bimanual.tasks.lift_tray import TwoArmLiftTray
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import DatasetError
from mgtorch.render import offscreen_available

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # everything below is local; no test may reach the hub
lerobot_dataset = pytest.importorskip(
    "lerobot.datasets.lerobot_dataset",
    reason='lerobot 0.4.4 is not installed (pip install -e ".[lerobot]" && pip install --no-deps lerobot==0.4.4)')
LeRobotDataset = lerobot_dataset.LeRobotDataset

ARM_KEYS = ("eef_pos", "eef_quat", "gripper_qpos", "joint_pos", "joint_vel")  # 3 + 4 + 2 + 7 + 7 = 23 per arm
CAMERAS = ["agentview", "robot1_eye_in_hand"]
GL, NO_GL = offscreen_available()


@pytest.fixture(scope="module")
def generated(tray_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two demos of the two-arm generator (lift tray D0, transform) from the scripted source demos."""
    out = tmp_path_factory.mktemp("two_arm_lerobot") / "gen"
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        run_generation(GenerateConfig(task=TaskConfig("two_arm_lift_tray", "D0"), source=str(tray_source),
                                      out=str(out), num_demos=2, progress=False, physical_validity=False))
    finally:
        torch.set_num_threads(threads)
    return out / "demo.hdf5"


def test_lerobot_loads_both_arms_of_every_frame_as_the_two_arm_file(generated: Path) -> None:
    out = export_lerobot(generated, generated.parent.parent / "lowdim", progress=False)
    dataset = LeRobotDataset("local/lowdim", root=out)
    features = dataset.meta.features
    state_names = features["observation.state"]["names"]
    assert len(state_names) == 46 and state_names[0] == "robot0_eef_pos.x" and state_names[23] == "robot1_eef_pos.x"
    assert state_names[-1] == "robot1_joint_vel.joint7"
    assert features["action"]["names"][:2] == ["robot0.dx", "robot0.dy"]
    assert features["action"]["names"][7:] == ["robot1.dx", "robot1.dy", "robot1.dz", "robot1.drx", "robot1.dry",
                                               "robot1.drz", "robot1.gripper"]
    assert dataset.meta.robot_type == "bimanual_franka_panda" and not dataset.meta.camera_keys
    assert json.loads((out / "meta" / "mgtorch.json").read_text())["env_args"]["type"] == "mgtorch_bimanual"
    index = 0
    with h5py.File(generated, "r") as f:
        for episode, name in enumerate(list_demos(generated)):
            g = f[f"data/{name}"]
            state = np.concatenate([g[f"obs/robot{a}_{k}"][()] for a in (0, 1) for k in ARM_KEYS], axis=1)
            actions, rewards = g["actions"][()], g["rewards"][()]
            assert actions.shape[1] == 14
            for t in range(len(actions)):
                item = dataset[index]
                index += 1
                assert item["episode_index"].item() == episode and item["frame_index"].item() == t
                assert item["task"] == TwoArmLiftTray.instruction
                np.testing.assert_array_equal(item["observation.state"].numpy(), state[t].astype(np.float32))
                np.testing.assert_array_equal(item["observation.environment_state"].numpy(),
                                              g["obs/object"][t].astype(np.float32))
                np.testing.assert_array_equal(item["action"].numpy(), actions[t].astype(np.float32))
                assert item["next.success"].item() == (rewards[t] > 0)
            assert rewards[-1] == 1, "a kept demo ends in the task's success"
    assert index == len(dataset)


@pytest.mark.skipif(not GL, reason=f"no offscreen GL here ({NO_GL})")
def test_png_frames_of_a_two_arm_camera_file_load_as_its_images(generated: Path, tmp_path: Path) -> None:
    from mgtorch.render.states_to_obs import states_to_obs

    images = states_to_obs(generated, tmp_path / "image.hdf5", CAMERAS, 24, progress=False)
    out = export_lerobot(images, tmp_path / "png", images="png", progress=False)
    dataset = LeRobotDataset("local/png", root=out)
    assert sorted(dataset.meta.camera_keys) == [f"observation.images.{c}" for c in CAMERAS]
    with h5py.File(images, "r") as f:
        frames = {c: np.concatenate([f[f"data/{n}/obs/{c}_image"][()] for n in list_demos(images)]) for c in CAMERAS}
    assert len(dataset) == len(frames["agentview"])
    for i in range(len(dataset)):
        item = dataset[i]
        for c in CAMERAS:  # [3, H, W] float in [0, 1], as lerobot gives images
            got = (item[f"observation.images.{c}"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            np.testing.assert_array_equal(got, frames[c][i], err_msg=f"frame {i} {c}")


@pytest.mark.parametrize("kind, name", [("mgtorch", "two_arm_lift_tray"), ("mgtorch_bimanual", "stack")])
def test_an_env_args_type_that_does_not_fit_its_task_is_refused(generated: Path, tmp_path: Path, kind: str,
                                                                name: str) -> None:
    other = tmp_path / "other.hdf5"
    shutil.copy(generated, other)
    with h5py.File(other, "a") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        f["data"].attrs["env_args"] = json.dumps(env_args | {"type": kind, "env_name": name})
    with pytest.raises(DatasetError, match="'mgtorch_bimanual' for a two-arm task"):
        export_lerobot(other, tmp_path / "out")
    assert not (tmp_path / "out").exists()
