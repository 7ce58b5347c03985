"""robomimic HDF5 I/O: exact layout, round trips, atomic writes, crash-resume, helpful validation errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgtorch.data import robomimic_writer
from mgtorch.data.robomimic_io import (
    DatasetWriter,
    Episode,
    list_demos,
    read_dataset,
    read_episode,
    read_masks,
    validate_dataset,
    write_dataset,
)
from mgtorch.errors import DatasetError
from tests.episodes import ENV_ARGS, make_episode

REPO = Path(__file__).resolve().parents[1]


def assert_episode_equal(a: Episode, b: Episode) -> None:
    for name in ("actions", "states", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("obs", "next_obs", "datagen_info"):
        ta, tb = getattr(a, name), getattr(b, name)
        assert (ta is None) == (tb is None), name
        if ta is not None:
            assert ta.keys() == tb.keys(), name
            for key in ta:
                np.testing.assert_array_equal(ta[key], tb[key], err_msg=f"{name}/{key}")
                assert ta[key].dtype == tb[key].dtype, f"{name}/{key}"
    assert a.attrs == b.attrs
    if a.initial_state is None:
        assert b.initial_state is None
    else:
        np.testing.assert_array_equal(a.initial_state, b.initial_state)


def test_layout_is_robomimic(tmp_path: Path) -> None:
    eps = [make_episode(i) for i in range(3)]
    path = tmp_path / "demo.hdf5"
    masks = {"train": ["demo_0", "demo_2"], "valid": ["demo_1"]}
    write_dataset(path, eps, ENV_ARGS, extra_attrs={"generator": "mgtorch"}, masks=masks)
    with h5py.File(path, "r") as f:
        assert set(f) == {"data", "mask"}
        assert sorted(f["data"]) == ["demo_0", "demo_1", "demo_2"]
        assert f["data"].attrs["total"] == sum(ep.num_samples for ep in eps)
        assert json.loads(f["data"].attrs["env_args"]) == ENV_ARGS
        assert f["data"].attrs["generator"] == "mgtorch"
        for i, ep in enumerate(eps):
            g = f[f"data/demo_{i}"]
            assert set(g) == {"actions", "states", "rewards", "dones", "obs", "next_obs", "datagen_info"}
            assert g.attrs["num_samples"] == ep.num_samples
            assert g.attrs["seed"] == i and g.attrs["adapt"] == "dmp"
            assert g["states"].dtype == np.float64 and g["states"].shape == (ep.num_samples, 10)
            assert g["actions"].dtype == np.float64 and g["dones"].dtype == np.int64
            assert g["obs/agentview_image"].dtype == np.uint8
            assert g["obs/robot0_eef_pos"].dtype == np.float32
            assert set(g["datagen_info/object_poses"]) == {"cubeA", "cubeB"}
            assert g["datagen_info/object_poses/cubeA"].shape == (ep.num_samples, 4, 4)
        # as robomimic's train_utils reads masks
        assert f["mask/train"].dtype.kind == "S"
        assert [x.decode() for x in f["mask/train"][:]] == ["demo_0", "demo_2"]
        assert [x.decode() for x in f["mask/valid"][:]] == ["demo_1"]
    assert read_masks(path) == masks


def test_round_trip_every_array(tmp_path: Path) -> None:
    eps = [make_episode(0), make_episode(1, next_obs=True, initial=True), make_episode(2, T=1)]
    eps[0].datagen_info = None
    path = tmp_path / "rt.hdf5"
    write_dataset(path, eps, ENV_ARGS, extra_attrs={"n_src": 2})
    back, env_args, attrs = read_dataset(path)
    assert env_args == ENV_ARGS
    assert attrs == {"n_src": 2}
    assert len(back) == 3
    assert_episode_equal(eps[1], back[1])
    assert_episode_equal(eps[1], read_episode(path, "demo_1"))
    np.testing.assert_array_equal(back[1].start_state, eps[1].initial_state)
    np.testing.assert_array_equal(back[0].start_state, eps[0].states[0])
    for src, got in ((eps[0], back[0]), (eps[2], back[2])):
        # next_obs was derived: o_{t+1}, last observation repeated
        derived = {k: np.concatenate([v[1:], v[-1:]]) for k, v in src.obs.items()}
        assert_episode_equal(Episode(**{**src.__dict__, "next_obs": derived}), got)


def test_nested_datagen_info(tmp_path: Path) -> None:
    ep = make_episode(5)
    path = write_dataset(tmp_path / "dg.hdf5", [ep], ENV_ARGS)
    got = read_episode(path, "demo_0")
    assert set(got.datagen_info) == {"eef_pose", "object_poses/cubeA", "object_poses/cubeB"}
    with h5py.File(path, "r") as f:
        assert isinstance(f["data/demo_0/datagen_info/object_poses"], h5py.Group)
        np.testing.assert_array_equal(
            got.datagen_info["object_poses/cubeB"], ep.datagen_info["object_poses/cubeB"]
        )
        # an open file works too
        assert_episode_equal(read_episode(f, "demo_0"), got)


def test_numeric_demo_order(tmp_path: Path) -> None:
    eps = [make_episode(i, T=i + 1) for i in range(12)]
    path = write_dataset(tmp_path / "many.hdf5", eps, ENV_ARGS)
    names = list_demos(path)
    assert names == [f"demo_{i}" for i in range(12)]
    back, _, _ = read_dataset(path)
    assert [ep.num_samples for ep in back] == list(range(1, 13))


def test_write_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_dataset(tmp_path / "d.hdf5", [make_episode(0)], ENV_ARGS)
    before = path.read_bytes()

    def episodes_then_crash():
        yield make_episode(1)
        yield make_episode(2)
        raise RuntimeError("simulated crash while generating")

    with pytest.raises(RuntimeError, match="simulated crash"):
        write_dataset(path, episodes_then_crash(), ENV_ARGS)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]

    # a failure inside the HDF5 writing itself (not the caller's generator) is handled the same way
    def broken_write(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(robomimic_writer, "_write_demo", broken_write)
    with pytest.raises(OSError, match="disk full"):
        write_dataset(tmp_path / "new.hdf5", [make_episode(3)], ENV_ARGS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5"]


def test_bad_episodes_and_masks_are_refused(tmp_path: Path) -> None:
    ep = make_episode(0, T=4)
    ep.obs["robot0_eef_pos"] = ep.obs["robot0_eef_pos"][:3]
    with pytest.raises(DatasetError, match="obs/robot0_eef_pos.*3 steps"):
        write_dataset(tmp_path / "a.hdf5", [ep], ENV_ARGS)
    with pytest.raises(DatasetError, match="not in the dataset"):
        write_dataset(tmp_path / "a.hdf5", [make_episode(0)], ENV_ARGS, masks={"train": ["demo_7"]})
    with pytest.raises(DatasetError, match="JSON"):
        write_dataset(tmp_path / "a.hdf5", [make_episode(0)], {"f": object()})
    assert not list(tmp_path.iterdir())


def _crash_script(path: Path) -> str:
    # a child process appends 3 demos and dies without close(): no destructors, no HDF5 close
    return (
        "import os\n"
        "from mgtorch.data.robomimic_io import DatasetWriter\n"
        "from tests.episodes import ENV_ARGS, make_episode\n"
        f"w = DatasetWriter({str(path)!r}, ENV_ARGS)\n"
        "for i in range(3):\n"
        "    w.append(make_episode(i))\n"
        "os._exit(0)\n"
    )


def test_writer_resumes_after_crash(tmp_path: Path) -> None:
    path = tmp_path / "gen.hdf5"
    subprocess.run([sys.executable, "-c", _crash_script(path)], cwd=REPO, check=True, timeout=120)
    partial = tmp_path / "gen.hdf5.partial"
    assert partial.exists() and not path.exists()
    with h5py.File(partial, "a") as f:  # a demo the crash cut short: arrays but no num_samples
        f.create_dataset("data/demo_3/actions", data=np.zeros((5, 7)))
    with pytest.raises(DatasetError, match="resume=True"):
        validate_dataset(partial)

    with DatasetWriter(path, ENV_ARGS, resume=True) as w:
        assert w.num_demos == 3
        assert [w.append(make_episode(i)) for i in (3, 4)] == ["demo_3", "demo_4"]
        w.write_mask("train", ["demo_0", "demo_1", "demo_2", "demo_3"])
    assert not partial.exists()
    validate_dataset(path)
    back, env_args, _ = read_dataset(path)
    assert env_args == ENV_ARGS and len(back) == 5
    for i, ep in enumerate(back):
        assert_episode_equal(read_episode(path, f"demo_{i}"), ep)
        np.testing.assert_array_equal(ep.actions, make_episode(i).actions)
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["total"] == sum(ep.num_samples for ep in back)
    assert read_masks(path)["train"] == ["demo_0", "demo_1", "demo_2", "demo_3"]

    # resuming a finished file continues after its last demo, leaving it intact until close
    with DatasetWriter(path, ENV_ARGS, resume=True) as w:
        assert w.append(make_episode(5)) == "demo_5"
        assert len(list_demos(path)) == 5
    assert len(list_demos(path)) == 6


def test_writer_keeps_partial_on_error_and_refuses_other_env(tmp_path: Path) -> None:
    path = tmp_path / "gen.hdf5"
    with pytest.raises(RuntimeError), DatasetWriter(path, ENV_ARGS) as w:
        w.append(make_episode(0))
        w.flush()
        raise RuntimeError("worker died")
    assert not path.exists() and (tmp_path / "gen.hdf5.partial").exists()
    with pytest.raises(DatasetError, match="different env_args"):
        DatasetWriter(path, {**ENV_ARGS, "env_name": "Coffee"}, resume=True)
    w = DatasetWriter(path, ENV_ARGS, resume=True)
    bad = make_episode(1, T=4)
    bad.rewards = bad.rewards[:2]
    with pytest.raises(DatasetError, match="rewards"):
        w.append(bad)
    assert w.append(make_episode(1)) == "demo_1"
    assert w.close() == path and w.close() == path
    with pytest.raises(DatasetError, match="closed"):
        w.append(make_episode(2))
    assert list_demos(path) == ["demo_0", "demo_1"]
    with pytest.raises(DatasetError, match="different env_args"):  # and leaves no stray copy behind
        DatasetWriter(path, {"env_name": "Coffee"}, resume=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen.hdf5"]
    # without resume a fresh dataset replaces the old one on close
    with DatasetWriter(path, ENV_ARGS) as w:
        w.append(make_episode(9))
    assert list_demos(path) == ["demo_0"]


def test_writer_refuses_to_resume_a_file_written_with_other_extra_attrs(tmp_path: Path) -> None:
    path = tmp_path / "gen.hdf5"
    extra = {"adapt": "transform", "seed": 0, "success_hold_steps": 10}
    with DatasetWriter(path, ENV_ARGS, extra) as w:
        w.append(make_episode(0))
    before = path.read_bytes()
    for key, value in (("adapt", "dmp"), ("seed", 1), ("success_hold_steps", 0)):
        with pytest.raises(DatasetError, match=f"written with {key}={extra[key]!r}, not {value!r}"):
            DatasetWriter(path, ENV_ARGS, {**extra, key: value}, resume=True)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["gen.hdf5"]
    # the same settings, or a key the file lacks (written before it existed), resume and number on
    with DatasetWriter(path, ENV_ARGS, {**extra, "generator": "mgtorch"}, resume=True) as w:
        assert w.append(make_episode(1)) == "demo_1"
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["generator"] == "mgtorch" and int(f["data"].attrs["success_hold_steps"]) == 10


def _good(path: Path) -> Path:
    return write_dataset(path, [make_episode(0, T=4), make_episode(1, T=4)], ENV_ARGS)


def _no_data(path: Path) -> None:
    with h5py.File(path, "w") as f:
        f.create_group("mask")


def _no_demos(path: Path) -> None:
    with h5py.File(path, "w") as f:
        f.create_group("data").attrs["env_args"] = json.dumps(ENV_ARGS)


def _drop(key: str):
    def corrupt(path: Path) -> None:
        _good(path)
        with h5py.File(path, "a") as f:
            del f[f"data/demo_1/{key}"]

    return corrupt


def _edit_attrs(fn):
    def corrupt(path: Path) -> None:
        _good(path)
        with h5py.File(path, "a") as f:
            fn(f)

    return corrupt


CORRUPTIONS = {
    "missing": (lambda p: None, "not found.*python generate.py"),
    "not_hdf5": (lambda p: p.write_text("actions,states\n1,2\n"), "not an HDF5 file"),
    "no_data_group": (_no_data, "no 'data' group"),
    "no_demos": (_no_demos, "no demos.*python generate.py"),
    "no_actions": (_drop("actions"), "demo_1 lacks 'actions'"),
    "no_states": (_drop("states"), "demo_1 lacks 'states'"),
    "no_obs": (_drop("obs"), "demo_1 lacks 'obs'"),
    "bad_num_samples": (
        _edit_attrs(lambda f: f["data/demo_0"].attrs.__setitem__("num_samples", 9)),
        "demo_0/actions has 4 steps but num_samples is 9",
    ),
    "no_num_samples": (
        _edit_attrs(lambda f: f["data/demo_0"].attrs.__delitem__("num_samples")),
        "resume=True",
    ),
    "no_env_args": (
        _edit_attrs(lambda f: f["data"].attrs.__delitem__("env_args")),
        "no 'env_args'.*env_args=",
    ),
    "env_args_not_json": (
        _edit_attrs(lambda f: f["data"].attrs.__setitem__("env_args", "{env: Stack")),
        "'env_args' is not JSON",
    ),
    "mask_unknown_demo": (
        _edit_attrs(lambda f: f.create_dataset("mask/train", data=np.array([b"demo_0", b"demo_8"]))),
        "mask 'train' names missing demos",
    ),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_validate_names_problem_and_fix(tmp_path: Path, case: str) -> None:
    corrupt, message = CORRUPTIONS[case]
    path = tmp_path / "bad.hdf5"
    corrupt(path)
    with pytest.raises(DatasetError, match=message) as info:
        validate_dataset(path)
    assert str(path) in str(info.value)
    with pytest.raises(DatasetError):
        read_dataset(path)


def test_good_dataset_validates_and_helpers_raise_dataset_errors(tmp_path: Path) -> None:
    path = _good(tmp_path / "ok.hdf5")
    validate_dataset(path)
    assert read_masks(path) == {}
    with pytest.raises(DatasetError, match="no demo 'demo_7'"):
        read_episode(path, "demo_7")
    with pytest.raises(DatasetError, match="not found"):
        list_demos(tmp_path / "nope.hdf5")
    with pytest.raises(DatasetError, match="not found"):
        read_masks(tmp_path / "missing.hdf5")


def test_optional_gzip_and_empty_mask(tmp_path: Path) -> None:
    ep = make_episode(3)
    path = write_dataset(tmp_path / "gz.hdf5", [ep], ENV_ARGS, masks={"valid": []}, compression="gzip")
    with h5py.File(path, "r") as f:
        assert f["data/demo_0/obs/agentview_image"].compression == "gzip"
    with h5py.File(write_dataset(tmp_path / "raw.hdf5", [ep], ENV_ARGS), "r") as f:
        assert f["data/demo_0/actions"].compression is None
    assert read_masks(path) == {"valid": []}
    assert_episode_equal(read_episode(path, "demo_0"), read_episode(tmp_path / "raw.hdf5", "demo_0"))
