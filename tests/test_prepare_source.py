"""`python -m mgtorch.datagen.prepare_source`: demos without datagen_info become a source file.

The reference is a file the recorder wrote (datagen_info taken while the demo ran); with its datagen_info
stripped (and, in the second case, everything but states and actions), the import must give back the same
arrays, bit for bit: restoring a state reproduces MuJoCo's positions, contacts and the measured pose exactly,
and the target comes from the same delta convention the recorder's step applied.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgtorch.datagen.prepare_source import main, prepare_source
from mgtorch.datagen.source import load_source_demos
from mgtorch.envs.registry import get_task
from mgtorch.errors import ConfigError, DatasetError


def strip(src: Path, dst: Path, keys: tuple[str, ...]) -> Path:
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        for g in f["data"].values():
            for key in keys:
                del g[key]
    return dst


def groups_equal(a: h5py.Group, b: h5py.Group, where: str) -> None:
    names: list[str] = []
    a.visit(lambda n: names.append(n) if isinstance(a[n], h5py.Dataset) else None)
    assert names, where
    for n in names:
        x, y = a[n][()], b[n][()]
        assert x.dtype == y.dtype, f"{where}/{n}"
        np.testing.assert_array_equal(x, y, err_msg=f"{where}/{n}")


@pytest.mark.parametrize("task", ["stack", "square"])
def test_import_gives_back_the_recorded_datagen_info(task: str, request: pytest.FixtureRequest,
                                                     tmp_path: Path) -> None:
    src = request.getfixturevalue(f"{task}_source")
    out = prepare_source(strip(src, tmp_path / "stripped.hdf5", ("datagen_info",)), tmp_path / "imported.hdf5",
                         task, progress=False)
    with h5py.File(src) as a, h5py.File(out) as b:
        assert sorted(a["data"]) == sorted(b["data"])
        for name in a["data"]:
            groups_equal(a["data"][name]["datagen_info"], b["data"][name]["datagen_info"], f"{task} {name}")
    segmented = load_source_demos(out, get_task(task, "D0"))
    assert [d.bounds for d in segmented] == [d.bounds for d in load_source_demos(src, get_task(task, "D0"))]


def test_import_of_states_and_actions_alone_rebuilds_the_rest(stack_source: Path, tmp_path: Path) -> None:
    bare = strip(stack_source, tmp_path / "bare.hdf5", ("datagen_info", "obs", "next_obs", "rewards", "dones"))
    with h5py.File(bare, "r+") as f:  # as from another recorder: no env_args of ours, no num_samples
        f["data"].attrs["env_args"] = json.dumps({"env_name": "Stack", "type": 1})
        for g in f["data"].values():
            del g.attrs["num_samples"]
    out = prepare_source(bare, tmp_path / "imported.hdf5", "stack", progress=False)
    with h5py.File(stack_source) as a, h5py.File(out) as b:
        assert json.loads(b["data"].attrs["env_args"])["env_name"] == "stack"
        assert json.loads(b["data"].attrs["source_env_args"])["env_name"] == "Stack"
        for name in a["data"]:
            ga, gb = a["data"][name], b["data"][name]
            for key in ("datagen_info", "obs", "next_obs"):
                groups_equal(ga[key], gb[key], f"{name}/{key}")
            for key in ("rewards", "dones"):
                np.testing.assert_array_equal(ga[key][()], gb[key][()], err_msg=f"{name}/{key}")
            assert int(gb.attrs["num_samples"]) == int(ga.attrs["num_samples"])


def test_import_refuses_what_it_cannot_import(stack_source: Path, square_source: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="already holds datagen_info; pass --overwrite"):
        prepare_source(stack_source, tmp_path / "a.hdf5", "stack", progress=False)
    again = prepare_source(stack_source, tmp_path / "a.hdf5", "stack", overwrite=True, progress=False)
    assert load_source_demos(again, get_task("stack", "D0"))
    with pytest.raises(ConfigError, match="recorded in task 'stack', not 'square'; pass --task stack"):
        prepare_source(strip(stack_source, tmp_path / "s.hdf5", ("datagen_info",)), tmp_path / "b.hdf5", "square",
                       progress=False)
    foreign = strip(square_source, tmp_path / "q.hdf5", ("datagen_info",))
    with h5py.File(foreign, "r+") as f:
        f["data"].attrs["env_args"] = json.dumps({"env_name": "NutAssemblySquare"})
    with pytest.raises(DatasetError, match=r"do not fit task 'stack'.*another task or model"):
        prepare_source(foreign, tmp_path / "c.hdf5", "stack", progress=False)
    assert not (tmp_path / "c.hdf5").exists() and not list(tmp_path.glob("c.hdf5.tmp-*"))


def test_cli_prints_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "missing.hdf5"), str(tmp_path / "out.hdf5"), "--task", "stack"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "missing.hdf5 not found" in err[0]


@pytest.mark.parametrize("task", ["two_arm_lift_tray", "stack"])
def test_two_arm_demos_are_refused_naming_where_two_arm_sources_come_from(tray_source: Path, tmp_path: Path,
                                                                          task: str) -> None:
    two_arm = strip(tray_source, tmp_path / "tray.hdf5", ("datagen_info",))  # env_args of type mgtorch_bimanual
    with pytest.raises(ConfigError, match=r"tray\.hdf5: prepare_source imports single-arm demos only.*"
                                          r"python generate\.py task=<two-arm task>"):
        prepare_source(two_arm, tmp_path / "out.hdf5", task, progress=False)
    assert not list(tmp_path.glob("out.hdf5*"))
