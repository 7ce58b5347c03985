"""Bad input files stop where they load, with a DatasetError naming the file, demo, key and step.

Every bad file is a copy of a real recorded source file (tests/sources.py) edited with h5py, then read back by
the loaders a user's command goes through: `load_source_demos` (and `run_generation` behind `generate.py`),
`SequenceDataset` and the trainer, and the reader's file opening (truncated, corrupt, locked, unreadable files).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.cli import run_cli
from mgtorch.data.robomimic_io import first_nonfinite_step, read_dataset, validate_dataset
from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.datagen.source import SOURCE_DOC, load_source_demos
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.registry import get_task
from mgtorch.errors import DatasetError
from mgtorch.training.dataset import SequenceDataset
from mgtorch.training.trainer import DataConfig, TrainConfig, train
from models.normalizer import Normalizer

REPO = Path(__file__).resolve().parents[1]
INFO = "data/{demo}/datagen_info/"


def edited(src: Path, dst: Path, key: str, edit: Callable[[np.ndarray], np.ndarray]) -> Path:
    """A copy of `src` at `dst` whose dataset `key` (e.g. "data/demo_1/actions") is replaced by edit(its value)."""
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        value = edit(f[key][()].copy())
        del f[key]
        f[key] = value
    return dst


def put(step: int, value: float) -> Callable[[np.ndarray], np.ndarray]:
    """An edit that writes `value` into every entry of step `step`."""
    def edit(a: np.ndarray) -> np.ndarray:
        a[step] = value
        return a
    return edit


def num_samples(path: Path, demo: str) -> int:
    with h5py.File(path, "r") as f:
        return int(f["data"][demo].attrs["num_samples"])


# ---------------------------------------------------------------------------------------------- source files


@pytest.mark.parametrize(("key", "value"), [
    ("datagen_info/target_pose", np.nan), ("datagen_info/eef_pose", np.inf),
    ("datagen_info/object_poses/cubeB", -np.inf), ("datagen_info/gripper_action", np.nan),
    ("datagen_info/subtask_term_signals/grasp", np.nan), ("actions", np.nan),
])
def test_source_non_finite_value_names_file_demo_key_and_step(stack_source: Path, tmp_path: Path, key: str,
                                                              value: float) -> None:
    path = edited(stack_source, tmp_path / "src.hdf5", f"data/demo_2/{key}", put(17, value))
    with pytest.raises(DatasetError) as info:
        load_source_demos(path, get_task("stack"))
    assert str(info.value) == (f"{path}:demo_2 {key} is not finite at step 17 ({value}); re-record or repair this "
                               f"demo")


def test_first_nonfinite_step_is_the_first_bad_step() -> None:
    a = np.zeros((30, 4, 4))
    assert first_nonfinite_step(a) is None
    a[21, 2, 3], a[9, 0, 1] = np.inf, np.nan
    assert first_nonfinite_step(a) == 9
    assert first_nonfinite_step(np.arange(5)) is None  # integers are finite


@pytest.mark.parametrize(("shape", "message"), [
    ((3, 4), r"has shape \[{T}, 3, 4\], not \[{T}, 4, 4\] \(one 4x4 pose per step\)"),
    ((16,), r"has shape \[{T}, 16\], not \[{T}, 4, 4\]"),
])
def test_source_pose_of_wrong_shape_names_shapes(stack_source: Path, tmp_path: Path, shape: tuple[int, ...],
                                                 message: str) -> None:
    T = num_samples(stack_source, "demo_1")
    path = edited(stack_source, tmp_path / "src.hdf5", "data/demo_1/datagen_info/target_pose",
                  lambda a: a.reshape(T, 16)[:, : int(np.prod(shape))].reshape(T, *shape))
    with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_1 datagen_info/target_pose ") +
                       message.format(T=T)):
        load_source_demos(path, get_task("stack"))


def _scale_rotation(a: np.ndarray) -> np.ndarray:
    a[4, :3, :3] *= 1.01  # 1% scale: |R^T R - I| = 0.02 > 1e-3
    return a


def _reflect(a: np.ndarray) -> np.ndarray:
    a[4, :3, 0] *= -1  # still orthonormal, det -1
    return a


def _bottom_row(a: np.ndarray) -> np.ndarray:
    a[4, 3, :3] = 0.5
    return a


@pytest.mark.parametrize("edit", [_scale_rotation, _reflect, _bottom_row])
def test_source_pose_that_is_not_rigid_names_step(stack_source: Path, tmp_path: Path, edit) -> None:
    path = edited(stack_source, tmp_path / "src.hdf5", "data/demo_0/datagen_info/object_poses/cubeA", edit)
    with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_0 datagen_info/object_poses/cubeA is not a "
                                                     "rigid transform at step 4 (")):
        load_source_demos(path, get_task("stack"))


def test_source_float32_poses_and_flat_gripper_are_accepted(stack_source: Path, tmp_path: Path) -> None:
    """Files written by other tools store float32 poses and gripper commands [T]; both load as float64."""
    path = edited(stack_source, tmp_path / "src.hdf5", "data/demo_0/datagen_info/target_pose",
                  lambda a: a.astype(np.float32))
    with h5py.File(path, "a") as f:
        g = f["data/demo_0/datagen_info"]
        flat = g["gripper_action"][()].reshape(-1)
        del g["gripper_action"]
        g["gripper_action"] = flat
    demo = load_source_demos(path, get_task("stack"))[0]
    reference = load_source_demos(stack_source, get_task("stack"))[0]
    assert demo.gripper.shape == (len(demo), 1) and demo.target_poses.dtype == np.float64
    np.testing.assert_array_equal(demo.gripper[:, 0], flat)
    np.testing.assert_allclose(demo.target_poses, reference.target_poses, atol=1e-6)


def test_source_lacking_object_poses_lists_those_found_and_points_at_the_doc(stack_source: Path,
                                                                            tmp_path: Path) -> None:
    path = tmp_path / "src.hdf5"
    shutil.copy(stack_source, path)
    with h5py.File(path, "a") as f:
        for demo in f["data"]:
            g = f["data"][demo]["datagen_info/object_poses"]
            g.move("cubeB", "block")
            del g["cubeA"]
    with pytest.raises(DatasetError) as info:
        load_source_demos(path, get_task("stack"))
    assert str(info.value).startswith(f"{path}:demo_0: datagen_info has object poses for ['block'], task 'stack' "
                                      f"needs ['cubeA', 'cubeB']")
    assert SOURCE_DOC in str(info.value)


def test_source_doc_section_exists_and_lists_the_keys() -> None:
    """The errors point at docs/generation.md#source-files: the section exists and names every key checked."""
    doc_path, anchor = SOURCE_DOC.split("#")
    text = (REPO / doc_path).read_text()
    section = text.split("\n## Source files\n")[1].split("\n## ")[0]
    assert anchor == "source-files"
    for key in ("eef_pose", "target_pose", "object_poses/<name>", "gripper_action", "subtask_term_signals/<signal>",
                "[T, 7]"):
        assert f"`{key}`" in section


def test_source_without_datagen_info_points_at_the_doc(stack_source: Path, tmp_path: Path) -> None:
    path = tmp_path / "src.hdf5"
    shutil.copy(stack_source, path)
    with h5py.File(path, "a") as f:
        del f["data/demo_0/datagen_info/target_pose"]
    with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_0 lacks datagen_info ['target_pose']; ") +
                       ".*" + re.escape(SOURCE_DOC)):
        load_source_demos(path, get_task("stack"))


@pytest.mark.parametrize("bad", ["nan", "shape"])
def test_generation_from_a_bad_source_writes_nothing(stack_source: Path, tmp_path: Path, bad: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """generate.py's path (run_cli -> run_generation) stops with status 2 before the out folder exists, so no
    config.yaml or demo.hdf5.partial is left that would advise resume=true."""
    T = num_samples(stack_source, "demo_3")
    edit = put(40, np.nan) if bad == "nan" else (lambda a: a[:, :3, :])
    source = edited(stack_source, tmp_path / "src.hdf5", "data/demo_3/datagen_info/target_pose", edit)
    out = tmp_path / "out"
    cfg = GenerateConfig(task=TaskConfig("stack", "D0"), source=str(source), out=str(out), num_demos=1,
                         progress=False, physical_validity=False)
    with pytest.raises(SystemExit) as info:
        run_cli(lambda: run_generation(cfg, config_yaml="task: stack\n"))
    assert info.value.code == 2
    expected = "is not finite at step 40 (nan)" if bad == "nan" else f"has shape [{T}, 3, 4], not [{T}, 4, 4]"
    assert capsys.readouterr().err.startswith(f"error: {source}:demo_3 datagen_info/target_pose {expected}")
    assert not out.exists()


# ------------------------------------------------------------------------------------------- training datasets


def test_nan_in_a_held_out_demo_stops_both_splits_naming_it(stack_source: Path, tmp_path: Path) -> None:
    """4 demos, no masks: demo_3 is the held-out one; its NaN stops the train split's load too (the trainer would
    otherwise report valid_loss NaN)."""
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_3/obs/object", put(12, np.nan))
    assert SequenceDataset(stack_source, split="valid").demo_names == ["demo_3"]
    for split in ("train", "valid"):
        with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_3 obs/object is not finite at step 12 "
                                                         "(nan)")):
            SequenceDataset(path, split=split)


def test_training_on_a_nan_demo_stops_before_writing(stack_source: Path, tmp_path: Path) -> None:
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_0/actions", put(5, np.inf))
    cfg = TrainConfig(data=DataConfig(path=str(path)), steps=1, out=str(tmp_path / "run"))
    with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_0 actions is not finite at step 5 (inf)")):
        train(cfg)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()


def test_obs_keys_not_used_may_hold_nan(stack_source: Path, tmp_path: Path) -> None:
    """Only what training reads is checked: NaN joint velocities do not stop a policy on the default keys."""
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_1/obs/robot0_joint_vel", put(3, np.nan))
    ds = SequenceDataset(path, split="all")
    assert torch.isfinite(ds.all_steps()[0]).all()
    with pytest.raises(DatasetError, match=r"demo_1 obs/robot0_joint_vel is not finite at step 3"):
        SequenceDataset(path, obs_keys=("robot0_eef_pos", "robot0_joint_vel"), split="all")


def test_obs_overflowing_float32_is_not_finite(stack_source: Path, tmp_path: Path) -> None:
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_2/obs/robot0_eef_pos", put(7, 1e300))
    with pytest.raises(DatasetError, match=r"demo_2 obs/robot0_eef_pos is not finite at step 7 \(inf\)"):
        SequenceDataset(path, split="all")


def test_absolute_actions_check_target_pose_and_delta_ignores_it(stack_source: Path, tmp_path: Path) -> None:
    path = edited(stack_source, tmp_path / "d.hdf5", INFO.format(demo="demo_1") + "target_pose", put(30, np.nan))
    assert len(SequenceDataset(path, split="all", action_space="delta")) > 0
    with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_1 datagen_info/target_pose is not finite at "
                                                     "step 30 (nan)")):
        SequenceDataset(path, split="all", action_space="absolute")


@pytest.mark.parametrize("width", [6, 9])
def test_actions_of_the_wrong_width_name_found_and_expected(stack_source: Path, tmp_path: Path, width: int) -> None:
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_2/actions",
                  lambda a: np.concatenate([a, a], axis=1)[:, :width])
    for action_space in ("delta", "absolute"):
        with pytest.raises(DatasetError, match=re.escape(f"{path}:demo_2 actions have width {width}, expected 7")):
            SequenceDataset(path, split="all", action_space=action_space)


def test_obs_width_that_differs_between_demos_names_both(stack_source: Path, tmp_path: Path) -> None:
    path = edited(stack_source, tmp_path / "d.hdf5", "data/demo_1/obs/object", lambda a: a[:, :-2])
    with pytest.raises(DatasetError) as info:
        SequenceDataset(path, split="all")
    width = read_dataset(stack_source)[0][0].obs["object"].shape[1]
    assert str(info.value).startswith(f"{path}:demo_1 obs/object has {width - 2} values per step, {path}:demo_0 "
                                      f"has {width}")


def test_normaliser_names_the_non_finite_entry_and_empty_data() -> None:
    x = torch.zeros(50, 4)
    x[31, 2] = float("nan")
    with pytest.raises(DatasetError, match=r"non-finite data \(nan at sample 31, feature 2 of 4\)"):
        Normalizer(4).fit(x)
    with pytest.raises(DatasetError, match=r"no samples \(\[0, 4\]\)"):
        Normalizer(4).fit(torch.zeros(0, 4))


# ----------------------------------------------------------------------------------------- unreadable files


def _truncated(src: Path, dst: Path) -> None:
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


def _text(src: Path, dst: Path) -> None:
    dst.write_text("actions,states\n1,2\n")


def _empty(src: Path, dst: Path) -> None:
    dst.write_bytes(b"")


def _corrupt_chunk(src: Path, dst: Path) -> None:
    """A compressed dataset whose stored bytes are garbage: the file opens, reading the dataset fails."""
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        g = f["data/demo_1/obs"]
        value = g["object"][()]
        del g["object"]
        ds = g.create_dataset("object", data=value, compression="gzip", chunks=value.shape)
        chunk = ds.id.get_chunk_info(0)
    with open(dst, "r+b") as fh:
        fh.seek(chunk.byte_offset)
        fh.write(b"\xa5" * chunk.size)


@pytest.mark.parametrize(("make", "reason"), [
    (_truncated, "truncated file: eof = "), (_text, "file signature not found"), (_empty, "file signature not found"),
    (_corrupt_chunk, ""),
])
def test_truncated_or_corrupt_file_says_so(stack_source: Path, tmp_path: Path, make, reason: str) -> None:
    path = tmp_path / "bad.hdf5"
    make(stack_source, path)
    expected = re.escape(f"{path} is truncated or corrupt (not an HDF5 file h5py can read: {reason}") + \
        r".*\); regenerate it or restore it from a copy$"
    for load in (lambda: load_source_demos(path, get_task("stack")), lambda: SequenceDataset(path, split="all")):
        with pytest.raises(DatasetError, match=expected) as info:
            load()
        assert "permission" not in str(info.value) and "another process" not in str(info.value)


def test_file_locked_by_a_writing_process_says_so(stack_source: Path, tmp_path: Path) -> None:
    if os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() == "FALSE":
        pytest.skip("HDF5 file locking is switched off in this environment")
    path = tmp_path / "src.hdf5"
    shutil.copy(stack_source, path)
    writer = subprocess.Popen([sys.executable, "-c", "import sys, h5py; f = h5py.File(sys.argv[1], 'a'); "
                               "print('open', flush=True); sys.stdin.read()", str(path)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout is not None and writer.stdout.readline().strip() == "open"
        with pytest.raises(DatasetError, match=re.escape(f"{path} is locked by another process (unable to lock "
                                                         "file: another process is writing it); wait")):
            validate_dataset(path)
    finally:
        writer.communicate("", timeout=30)
    validate_dataset(path)  # readable again once the writer has closed it


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their permissions")
def test_unreadable_file_says_permission_denied(stack_source: Path, tmp_path: Path) -> None:
    path = tmp_path / "src.hdf5"
    shutil.copy(stack_source, path)
    path.chmod(0)
    try:
        with pytest.raises(DatasetError, match=re.escape(f"{path} cannot be read: permission denied")):
            load_source_demos(path, get_task("stack"))
    finally:
        path.chmod(0o644)
