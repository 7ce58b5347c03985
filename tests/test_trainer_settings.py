"""The trainer's run settings: device and threads, the precision a resume compares, the evaluation scenes, and
what happens to validation when a file has no held-out demos."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError, DatasetError
from mgtorch.training.checkpoint_eval import evaluate_checkpoint
from mgtorch.training.evaluation import EVAL_SCENE_SEED
from mgtorch.training.precision import resolve_precision
from mgtorch.training.trainer import PolicySelect, TrainConfig, train


def small(data: Path, out: Path, **kwargs: object) -> TrainConfig:
    values = {"steps": 4, "batch_size": 16, "eval_every": 0, "eval_episodes": 0, "ckpt_every": 2, "log_every": 1,
              "wandb": "disabled", "progress": False, **kwargs}
    cfg = TrainConfig(policy=PolicySelect("bc", {"hidden_dims": [32]}), out=str(out), **values)  # type: ignore[arg-type]
    cfg.data.path = str(data)
    return cfg


# --- device and threads -----------------------------------------------------------------------------------------
def test_the_device_and_threads_that_ran_are_in_the_summary(demo_file: Path, tmp_path: Path) -> None:
    gpu = torch.cuda.is_available()
    auto = train(small(demo_file, tmp_path / "auto"))
    assert auto["device"] == ("cuda" if gpu else "cpu") and auto["threads"] == 1 == torch.get_num_threads()
    assert json.loads((tmp_path / "auto" / "summary.json").read_text())["device"] == auto["device"]
    torch.set_num_threads(2)
    cpu = train(small(demo_file, tmp_path / "cpu", device="cpu", threads=0))  # 0: torch's setting is left alone
    assert cpu["device"] == "cpu" and cpu["threads"] == 2 == torch.get_num_threads()
    torch.set_num_threads(1)
    if not gpu:  # same data, same seed, same device: the same weights whichever way the device was named
        a, b = (torch.load(tmp_path / run / "last.pt", weights_only=True)["state_dict"] for run in ("auto", "cpu"))
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_device_that_is_not_there_is_refused_before_anything_is_written(demo_file: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"device must be one of \['auto', 'cpu', 'cuda'\], got 'tpu'"):
        TrainConfig(device="tpu")
    with pytest.raises(ConfigError, match="threads must be an integer >= 0"):
        TrainConfig(threads=-1)
    if torch.cuda.is_available():
        summary = train(small(demo_file, tmp_path / "cuda", device="cuda"))
        assert summary["device"] == "cuda"
        return
    with pytest.raises(ConfigError, match=r"device=cuda but torch sees no CUDA GPU here .*pass device=cpu"):
        train(small(demo_file, tmp_path / "cuda", device="cuda"))
    assert not (tmp_path / "cuda").exists()


# --- precision --------------------------------------------------------------------------------------------------
def test_resume_compares_the_precision_asked_and_the_summary_records_the_one_run(demo_file: Path,
                                                                                 tmp_path: Path) -> None:
    out = tmp_path / "run"
    summary = train(small(demo_file, out, steps=2))
    assert summary["precision"] == resolve_precision("auto") in ("fp32", "bf16")
    state = torch.load(out / "last.pt", weights_only=True)["extra"]["train_state"]
    assert state["settings"]["precision"] == "auto"  # what another machine resolves otherwise still matches
    assert train(small(demo_file, out, steps=3, resume=True))["steps"] == 3
    with pytest.raises(ConfigError, match="precision: 'auto' there, 'fp32' here"):
        train(small(demo_file, out, steps=4, resume=True, precision="fp32"))


# --- evaluation scenes ------------------------------------------------------------------------------------------
def test_every_training_seed_is_evaluated_on_the_same_scenes(demo_file: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    seeds: list[int] = []
    reset = ManipulationEnv.reset

    def recording_reset(self: ManipulationEnv, seed: int | None = None, **kwargs: object) -> dict:
        seeds.append(seed)
        return reset(self, seed=seed, **kwargs)

    monkeypatch.setattr(ManipulationEnv, "reset", recording_reset)
    scenes = {}
    for seed in (0, 1):
        seeds.clear()
        train(small(demo_file, tmp_path / f"seed{seed}", seed=seed, eval_episodes=3, eval_horizon=2))
        scenes[seed] = list(seeds)
    assert scenes[0] == scenes[1] == [EVAL_SCENE_SEED + i for i in range(3)]
    seeds.clear()
    best = tmp_path / "seed0" / "best.pt"
    evaluate_checkpoint(small(demo_file, tmp_path / "eval", seed=7, mode="eval", ckpt=str(best), eval_episodes=2,
                              eval_horizon=2))
    assert seeds == [EVAL_SCENE_SEED, EVAL_SCENE_SEED + 1]  # mode=eval scores on the same scenes


# --- held-out demos ---------------------------------------------------------------------------------------------
def test_a_file_without_held_out_demos_says_validation_is_off(demo_file: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    single = tmp_path / "single.hdf5"
    shutil.copyfile(demo_file, single)
    with h5py.File(single, "a") as f:
        for name in ("demo_1", "demo_2"):
            del f[f"data/{name}"]
        if "mask" in f:
            del f["mask"]
    capsys.readouterr()
    summary = train(small(single, tmp_path / "run", eval_every=2))
    err = capsys.readouterr().err
    assert err.count("no held-out demos: validation loss is off") == 1, err
    assert summary["valid_loss"] is None
    records = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(records) == 4 and not any("valid_loss" in r for r in records)


def test_a_broken_held_out_demo_is_a_dataset_error(demo_file: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken.hdf5"
    shutil.copyfile(demo_file, broken)
    with h5py.File(broken, "a") as f:
        if "mask" in f:
            del f["mask"]
        f.create_dataset("mask/train", data=np.array([b"demo_0", b"demo_1"]))
        f.create_dataset("mask/valid", data=np.array([b"demo_2"]))
        del f["data/demo_2/obs/object"]
    with pytest.raises(DatasetError, match=r"broken\.hdf5:demo_2 has no obs key\(s\) \['object'\]"):
        train(small(broken, tmp_path / "run"))
