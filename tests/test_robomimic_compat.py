"""robomimic 0.3.0 itself reads and trains on the files mgtorch writes (docs/robomimic.md).

A small generated Stack D0 file is opened with robomimic's own ``SequenceDataset`` through the train and valid
masks and used to train robomimic's BC-RNN; the masks are compared with those robomimic's ``split_train_val.py``
writes into the same files. Skipped only where robomimic is not installed; CI installs it (.ci/run).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.data.robomimic_io import DatasetWriter, Episode, list_demos, read_episode, read_masks, write_dataset
from mgtorch.data.split import split_train_valid, write_split
from mgtorch.datagen.config import GenerateConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import ConfigError
from mgtorch.training.dataset import SequenceDataset as MGSequenceDataset

pytest.importorskip("robomimic")  # only the package: a broken install (e.g. without six) must fail, not skip

import robomimic.envs.env_base as EB  # noqa: E402
import robomimic.utils.env_utils as EnvUtils  # noqa: E402
import robomimic.utils.file_utils as FileUtils  # noqa: E402
import robomimic.utils.obs_utils as ObsUtils  # noqa: E402
from robomimic.algo import algo_factory  # noqa: E402
from robomimic.config import config_factory  # noqa: E402
from robomimic.scripts.split_train_val import split_train_val_from_hdf5  # noqa: E402
from robomimic.utils.dataset import SequenceDataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NUM_DEMOS = 4
LOW_DIM = {"robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2, "object": 23}  # Stack's layout
SEQ = 10


@pytest.fixture(scope="module")
def generated(stack_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """demo.hdf5 of a 4-demo Stack D0 generation run (seed 0), as generate.py writes it."""
    out = tmp_path_factory.mktemp("robomimic") / "run"
    threads = torch.get_num_threads()  # the in-process worker sets 1 thread; leave the test process as it was
    try:
        run_generation(GenerateConfig(task=TaskConfig("stack", "D0"), source=str(stack_source), num_demos=NUM_DEMOS,
                                      out=str(out), progress=False, physical_validity=False))
    finally:
        torch.set_num_threads(threads)
    return out / "demo.hdf5"


@pytest.fixture
def global_numpy_rng() -> Iterator[None]:
    """robomimic's split script draws from NumPy's global RNG: leave it as it was for the other tests."""
    state = np.random.get_state()
    yield
    np.random.set_state(state)


def robomimic_dataset(path: Path, split: str, pad: bool = True) -> SequenceDataset:
    return SequenceDataset(hdf5_path=str(path), obs_keys=tuple(LOW_DIM), dataset_keys=("actions", "rewards", "dones"),
                           seq_length=SEQ, pad_seq_length=pad, hdf5_cache_mode="all", filter_by_attribute=split)


def episode(i: int, T: int = 5) -> Episode:
    rng = np.random.default_rng(i)
    return Episode(actions=rng.normal(size=(T, 7)), states=rng.normal(size=(T, 9)),
                   obs={"robot0_eef_pos": rng.normal(size=(T, 3))}, rewards=np.zeros(T), dones=np.zeros(T))


def raw_masks(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {name: f["mask"][name][()] for name in ("train", "valid")}


def robomimics_masks(path: Path, ratio: float) -> dict[str, np.ndarray]:
    """The masks robomimic's split_train_val.py (``np.random.seed(0)``, then the split) writes into a copy."""
    copy = path.with_name(path.stem + "_robomimic.hdf5")
    shutil.copyfile(path, copy)
    np.random.seed(0)
    split_train_val_from_hdf5(str(copy), val_ratio=ratio)
    return raw_masks(copy)


def assert_same_masks(ours: dict[str, np.ndarray], theirs: dict[str, np.ndarray]) -> None:
    for name in ("train", "valid"):
        assert ours[name].dtype == theirs[name].dtype, name  # fixed-length bytes, "S" + the longest name
        assert ours[name].tolist() == theirs[name].tolist(), name


# ----------------------------------------------------------------------------------------- robomimic's dataset


def test_robomimic_sequence_dataset_reads_the_train_and_valid_masks(generated: Path) -> None:
    names = list_demos(generated)
    assert len(names) == NUM_DEMOS
    train, valid = robomimic_dataset(generated, "train"), robomimic_dataset(generated, "valid")
    assert sorted(train.demos + valid.demos) == sorted(names) and not set(train.demos) & set(valid.demos)
    assert len(valid.demos) == 1  # int(0.1 * 4) is 0: one demo is held out all the same
    lengths = {n: read_episode(generated, n).num_samples for n in names}
    # frame_stack 1, padded to the end: one window per step; unpadded: T - SEQ + 1 per demo
    assert len(train) == sum(lengths[n] for n in train.demos)
    assert len(robomimic_dataset(generated, "valid", pad=False)) == sum(lengths[n] - SEQ + 1 for n in valid.demos)
    item = train[0]
    assert {k: v.shape for k, v in item["obs"].items()} == {k: (SEQ, d) for k, d in LOW_DIM.items()}
    assert item["actions"].shape == (SEQ, 7)
    first = read_episode(generated, train.demos[0])  # the window holds the file's first SEQ steps
    np.testing.assert_array_equal(item["actions"], first.actions[:SEQ].astype(np.float32))  # robomimic's cast
    for key in LOW_DIM:
        np.testing.assert_array_equal(item["obs"][key], first.obs[key][:SEQ])
    last = train[lengths[train.demos[0]] - 1]  # the demo's last window: its last step, repeated
    np.testing.assert_array_equal(last["actions"], np.repeat(first.actions[-1:], SEQ, axis=0).astype(np.float32))
    # mgtorch's trainer holds out the same demos
    assert MGSequenceDataset(generated, split="valid").demo_names == valid.demos


def test_robomimic_bc_rnn_trains_on_a_generated_file(generated: Path) -> None:
    config = config_factory("bc")
    with config.values_unlocked():
        config.train.data = str(generated)
        config.train.seq_length = SEQ
        config.train.hdf5_filter_key, config.train.hdf5_validation_filter_key = "train", "valid"
        config.experiment.validate = True
        config.algo.rnn.enabled = True
        config.algo.rnn.horizon = SEQ
        config.algo.rnn.hidden_dim = 32
        config.algo.actor_layer_dims = ()
        config.observation.modalities.obs.low_dim = list(LOW_DIM)
    ObsUtils.initialize_obs_utils_with_config(config)
    shape_meta = FileUtils.get_shape_metadata_from_dataset(str(generated), all_obs_keys=list(LOW_DIM))
    assert shape_meta["ac_dim"] == 7 and dict(shape_meta["all_shapes"]) == {k: [d] for k, d in LOW_DIM.items()}
    torch.manual_seed(0)
    model = algo_factory(config.algo_name, config, obs_key_shapes=shape_meta["all_shapes"],
                         ac_dim=shape_meta["ac_dim"], device=torch.device("cpu"))
    assert type(model).__name__ == "BC_RNN"  # config_factory("bc") with rnn.enabled (gmm off by default)
    before = {k: v.clone() for k, v in model.nets.state_dict().items()}
    batches = torch.utils.data.DataLoader(robomimic_dataset(generated, "train"), batch_size=8, shuffle=True,
                                          generator=torch.Generator().manual_seed(0))

    def step(batch: dict, validate: bool) -> float:
        batch = model.postprocess_batch_for_training(model.process_batch_for_training(batch), None)
        return float(model.log_info(model.train_on_batch(batch, epoch=0, validate=validate))["Loss"])

    losses = [step(batch, validate=False) for batch, _ in zip(batches, range(3), strict=False)]
    assert len(losses) == 3 and np.isfinite(losses).all()
    after = model.nets.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before), "three gradient steps left every weight"
    valid = next(iter(torch.utils.data.DataLoader(robomimic_dataset(generated, "valid"), batch_size=8)))
    assert np.isfinite(step(valid, validate=True))  # robomimic's validation pass: no gradient, no update


def test_robomimic_cannot_build_our_environment(generated: Path) -> None:
    """env_args["type"] is "mgtorch", none of robomimic's EnvType integers: robomimic never mistakes the file
    for a robosuite one, and refuses to build the env (docs/robomimic.md: evaluate with train.py mode=eval)."""
    env_meta = FileUtils.get_env_metadata_from_dataset(str(generated))
    known = {v for k, v in vars(EB.EnvType).items() if k.endswith("_TYPE")}
    assert env_meta["type"] == "mgtorch" and env_meta["type"] not in known
    assert not EnvUtils.is_robosuite_env(env_meta)
    with pytest.raises(Exception, match="never reach"):
        EnvUtils.create_env_from_metadata(env_meta)


# ------------------------------------------------------------------------------------------ robomimic's split


@pytest.mark.parametrize(("n", "ratio"), [(12, 0.1), (25, 0.2), (40, 0.1)])
def test_the_split_is_robomimics_split_train_val(n: int, ratio: float, tmp_path: Path, global_numpy_rng: None) -> None:
    path = write_dataset(tmp_path / "d.hdf5", [episode(i) for i in range(n)], {"env_name": "x", "type": "mgtorch"})
    split = write_split(path, ratio)
    assert len(split["valid"]) == int(ratio * n)
    assert_same_masks(raw_masks(path), robomimics_masks(path, ratio))

    writer_path = tmp_path / "w.hdf5"  # what DatasetWriter writes on close, split with the same ratio
    with DatasetWriter(writer_path, {"env_name": "x", "type": "mgtorch"}, valid_ratio=ratio) as w:
        for i in range(n):
            w.append(episode(i))
    assert_same_masks(raw_masks(writer_path), raw_masks(path))


def test_a_resumed_file_is_split_over_all_its_demos(tmp_path: Path, global_numpy_rng: None) -> None:
    path, env_args = tmp_path / "gen.hdf5", {"env_name": "x", "type": "mgtorch"}
    with DatasetWriter(path, env_args) as w:
        for i in range(3):
            w.append(episode(i))
    assert read_masks(path) == split_train_valid(["demo_0", "demo_1", "demo_2"])
    with DatasetWriter(path, env_args, resume=True) as w:
        for i in range(3, 12):
            w.append(episode(i))
    masks = read_masks(path)
    assert sorted(masks["train"] + masks["valid"]) == sorted(f"demo_{i}" for i in range(12))
    assert_same_masks(raw_masks(path), robomimics_masks(path, 0.1))


def test_small_files_hold_out_one_demo_where_robomimic_holds_out_none(global_numpy_rng: None) -> None:
    assert split_train_valid([]) == {"train": [], "valid": []}
    assert split_train_valid(["demo_0"]) == {"train": ["demo_0"], "valid": []}
    for n in range(2, 10):
        split = split_train_valid([f"demo_{i}" for i in range(n)])
        assert len(split["valid"]) == 1 and len(split["train"]) == n - 1
    five = [f"demo_{i}" for i in range(5)]
    assert split_train_valid(five, valid_ratio=0.0) == {"train": five, "valid": []}
    assert split_train_valid(five, seed=1) != split_train_valid(five)  # the seed picks the held-out demo


def test_callers_masks_and_bad_ratios(tmp_path: Path) -> None:
    env_args = {"env_name": "x", "type": "mgtorch"}
    with DatasetWriter(tmp_path / "own.hdf5", env_args) as w:
        for i in range(4):
            w.append(episode(i))
        w.write_mask("train", ["demo_0", "demo_1", "demo_2", "demo_3"])
    assert read_masks(tmp_path / "own.hdf5") == {"train": ["demo_0", "demo_1", "demo_2", "demo_3"]}
    with DatasetWriter(tmp_path / "none.hdf5", env_args, valid_ratio=None) as w:
        w.append(episode(0))
    assert read_masks(tmp_path / "none.hdf5") == {}
    for ratio in (1.0, -0.1):
        with pytest.raises(ConfigError, match=r"\[0, 1\)"):
            DatasetWriter(tmp_path / "bad.hdf5", env_args, valid_ratio=ratio)
    assert not list(tmp_path.glob("bad.hdf5*"))  # refused before any file was made


def test_split_command_line(tmp_path: Path) -> None:
    path = write_dataset(tmp_path / "d.hdf5", [episode(i) for i in range(10)], {"env_name": "x", "type": "mgtorch"})

    def split(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "mgtorch.data.split", *args], cwd=REPO, capture_output=True,
                              text=True, timeout=120)

    proc = split(str(path), "--ratio", "0.2")
    assert proc.returncode == 0, proc.stderr
    assert "2 validation demonstrations out of 10" in proc.stdout
    assert read_masks(path) == split_train_valid([f"demo_{i}" for i in range(10)], 0.2)
    for args, message in (([str(tmp_path / "missing.hdf5")], "not found"), ([str(path), "--ratio", "1.5"], "[0, 1)")):
        proc = split(*args)
        assert proc.returncode == 2 and proc.stderr.startswith("error: ") and message in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
