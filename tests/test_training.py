"""Training pipeline: dataset windows, a few steps of every policy, checkpoints, rollouts and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mgtorch.demos.record import record_source_demos
from mgtorch.errors import DatasetError
from mgtorch.training.dataset import SequenceDataset
from mgtorch.training.trainer import PolicySelect, TrainConfig, evaluate, train
from models.checkpoint import load_policy
from models.registry import POLICIES, make_policy

REPO = Path(__file__).resolve().parents[1]
SMALL = {"diffusion": {"down_dims": [32, 64], "diffusion_step_embed_dim": 32, "num_inference_steps": 2,
                       "lr_warmup_steps": 0}}


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("data") / "src.hdf5"
    record_source_demos("stack", "D0", 3, path, progress=False)
    return path


def test_windows_are_edge_padded(demo_file: Path) -> None:
    ds = SequenceDataset(demo_file, seq_len=4, pad_before=1, pad_after=3, split="all")
    assert len(ds.demo_names) == 3
    T0 = len(ds.actions[0])
    assert len(ds) >= T0  # demo 0 alone gives T0 - 4 + 3 + 1 + 1 windows
    first = ds[0]
    assert first["obs"].shape == (4, ds.obs_dim) and first["actions"].shape == (4, 7)
    assert torch.equal(first["actions"][0], first["actions"][1])  # padded before: step 0 repeated
    last = ds[T0 - 4 + 3 + 1]  # the last window of demo 0 ends 3 steps past the end
    assert np.allclose(last["actions"][1:].numpy(), ds.actions[0][-1])
    train_ds = SequenceDataset(demo_file, seq_len=1, split="train")
    valid_ds = SequenceDataset(demo_file, seq_len=1, split="valid")
    assert sorted(train_ds.demo_names + valid_ds.demo_names) == ds.demo_names
    assert not set(train_ds.demo_names) & set(valid_ds.demo_names)


def test_missing_dataset_names_the_command(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="generate.py"):
        SequenceDataset(tmp_path / "nope.hdf5")
    cfg = TrainConfig(steps=1, out=str(tmp_path / "run"))
    cfg.data.path = str(tmp_path / "nope.hdf5")
    with pytest.raises(DatasetError, match="python generate.py task=<task>"):
        train(cfg)


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_train_and_reload(name: str, demo_file: Path, tmp_path: Path) -> None:
    cfg = TrainConfig(policy=PolicySelect(name, dict(SMALL.get(name, {}))), steps=10, batch_size=8,
                      eval_every=0, eval_episodes=0, out=str(tmp_path / name))
    cfg.data.path = str(demo_file)
    summary = train(cfg)
    assert summary["steps"] == 10 and np.isfinite(summary["loss"])
    lines = [json.loads(line) for line in (tmp_path / name / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["step"] == 10 and np.isfinite(lines[-1]["loss"])
    policy, meta = load_policy(summary["last"])
    again, _ = load_policy(summary["last"])
    assert meta["name"] == name
    obs = torch.randn(2, policy.obs_dim) * 0.1
    outs = []
    for p in (policy, again):
        p.reset()
        outs.append(p.act(obs, generator=torch.Generator().manual_seed(0)))
    assert outs[0].shape == (2, 7)
    assert torch.equal(outs[0], outs[1])
    assert Path(summary["best"]).is_file()


def test_evaluate_returns_a_rate(demo_file: Path) -> None:
    ds = SequenceDataset(demo_file, seq_len=1)
    policy = make_policy("bc", None, ds.obs_dim, ds.action_dim)
    policy.fit_normalizers(*ds.all_steps())
    rate = evaluate(policy, "stack", "D0", episodes=1, horizon=20, seed=0)
    assert 0.0 <= rate <= 1.0


def test_cli_trains_and_evaluates(demo_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli"
    base = [sys.executable, str(REPO / "train.py"), "policy=bc", f"hydra.run.dir={tmp_path / 'hydra'}"]
    run = subprocess.run([*base, f"data.path={demo_file}", "steps=5", "batch_size=8", "eval_episodes=1",
                          "eval_horizon=10", f"out={out}"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert records[-1]["step"] == 5 and 0.0 <= records[-1]["success_rate"] <= 1.0
    assert (out / "last.pt").is_file() and (out / "best.pt").is_file()
    ev = subprocess.run([*base, "mode=eval", f"ckpt={out / 'best.pt'}", "eval_episodes=1", "eval_horizon=10"],
                        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    assert 0.0 <= json.loads(ev.stdout.strip().splitlines()[-1])["success_rate"] <= 1.0
    bad = subprocess.run([*base, "+nonsense=1"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "nonsense" in bad.stderr
