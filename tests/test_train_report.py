"""Seed-sweep aggregation: a real `train.py -m seed=...` sweep, then `python -m mgtorch.training.report`."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgtorch.demos.record import record_source_demos
from mgtorch.errors import DatasetError
from mgtorch.training.report import aggregate, collect

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def generated_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two scripted demos, tagged as generation would tag them (`data` attr adapt)."""
    path = tmp_path_factory.mktemp("data") / "demo.hdf5"
    record_source_demos("stack", "D0", 2, path, progress=False)
    with h5py.File(path, "a") as f:
        f["data"].attrs["adapt"] = "transform"
    return path


def test_sweep_report(generated_file: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    sweep = subprocess.run(
        [sys.executable, str(REPO / "train.py"), "-m", "seed=0,1,2", "policy=bc", "+policy.overrides.hidden_dims=[32]",
         f"data.path={generated_file}", "steps=4", "batch_size=32", "precision=fp32", "eval_every=2", "eval_episodes=2",
         "eval_horizon=10", "wandb=disabled", f"out={runs}/bc_seed${{seed}}", f"hydra.sweep.dir={tmp_path / 'hydra'}"],
        cwd=REPO, capture_output=True, text=True, timeout=240)
    assert sweep.returncode == 0, sweep.stderr
    summaries = [json.loads((runs / f"bc_seed{s}" / "summary.json").read_text()) for s in (0, 1, 2)]
    assert [s["seed"] for s in summaries] == [0, 1, 2]
    for s in summaries:
        assert (s["task"], s["variant"], s["policy"], s["adapt"]) == ("stack", "D0", "bc", "transform")
        # 10-step rollouts cannot stack a cube: every evaluation scores 0
        assert s["steps"] == 4 and s["eval_episodes"] == 2 and s["best_success_rate"] == s["success_rate"] == 0.0
        assert s["wall_time_s"] > 0
        assert (s["batch_size"], s["precision"], s["policy_config"]["hidden_dims"]) == (32, "fp32", [32])
    # Two more groups written by hand, with rates far from 0 so that the std is not trivially 0: the same policy
    # at two network sizes (and budgets), which must not be averaged together.
    for seed, rate, dims, steps in ((0, 0.5, [64, 128], 4), (1, 0.8, [64, 128], 4), (0, 0.2, [256, 512], 8)):
        fake = tmp_path / "fake" / f"s{seed}_{dims[0]}"
        fake.mkdir(parents=True)
        (fake / "summary.json").write_text(json.dumps({
            **summaries[0], "policy": "diffusion", "seed": seed, "steps": steps, "success_rate": rate,
            "best_success_rate": rate + 0.1, "policy_config": {"down_dims": dims, "prediction_type": "sample"}}))

    report = tmp_path / "report"
    run = subprocess.run([sys.executable, "-m", "mgtorch.training.report", str(runs), str(tmp_path / "fake"),
                          "--out", str(report)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    rows = {(r["policy"], r["setting"]): r for r in csv.DictReader((report / "success_rates.csv").open())}
    assert sorted(rows) == [("bc", ""), ("diffusion", "down_dims=256,512"), ("diffusion", "down_dims=64,128")]
    bc = rows["bc", ""]
    assert (bc["batch_size"], bc["precision"], bc["data"]) == ("32", "fp32", generated_file.parent.name)
    assert (bc["task"], bc["variant"], bc["adapt"], bc["n_seeds"], bc["seeds"]) == ("stack", "D0", "transform", "3",
                                                                                     "0;1;2")
    for col, key in (("success", "success_rate"), ("best_success", "best_success_rate")):
        values = [s[key] for s in summaries]
        assert float(bc[f"{col}_mean"]) == pytest.approx(np.mean(values))
        assert float(bc[f"{col}_std"]) == pytest.approx(np.std(values, ddof=1))
    assert float(bc["wall_time_s_mean"]) == pytest.approx(np.mean([s["wall_time_s"] for s in summaries]))
    diffusion = rows["diffusion", "down_dims=64,128"]
    assert float(diffusion["success_mean"]) == pytest.approx(0.65)
    assert float(diffusion["success_std"]) == pytest.approx(np.std([0.5, 0.8], ddof=1))  # 0.2121, not 0.15
    assert float(diffusion["best_success_mean"]) == pytest.approx(0.75)
    wide = rows["diffusion", "down_dims=256,512"]
    assert (wide["n_seeds"], wide["steps"], float(wide["success_mean"]), wide["success_std"]) == ("1", "8", 0.2, "")

    md = (report / "success_rates.md").read_text()
    assert "| diffusion | down_dims=64,128 | 2 | 4 | 32 | 2 | 65.0 ± 21.2 | 75.0 ± 21.2 |" in md
    assert "| stack | D0 | transform | diffusion | down_dims=256,512 | 1 | 8 | 32 | 2 | 20.0 | 30.0 |" in md
    assert "| stack | D0 | transform | bc | - | 3 | 4 | 32 | 2 |" in md
    assert md in run.stdout
    import matplotlib.image

    image = matplotlib.image.imread(report / "success_rates.png")
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_report_without_runs_says_what_to_run(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="python train.py"):
        collect([tmp_path])


def test_a_field_older_summaries_lack_takes_its_default() -> None:
    """A summary written before a config field existed (here ``action_space``) trained with that field's default:
    it groups with newer runs that record the default, and apart from runs that set another value."""
    base = {"task": "stack", "variant": "D0", "policy": "diffusion", "adapt": "transform", "steps": 10,
            "batch_size": 8, "precision": "fp32", "data": "d/demo.hdf5", "eval_episodes": 2}
    runs = [{**base, "seed": 0, "success_rate": 0.4, "policy_config": {"lr": 1e-4}},
            {**base, "seed": 1, "success_rate": 0.6, "policy_config": {"lr": 1e-4, "action_space": "delta"}},
            {**base, "seed": 0, "success_rate": 0.9, "policy_config": {"lr": 1e-4, "action_space": "absolute"}}]
    rows = {r["setting"]: r for r in aggregate(runs)}
    assert sorted(rows) == ["action_space=absolute", "action_space=delta"]
    assert (rows["action_space=delta"]["n_seeds"], rows["action_space=delta"]["success_mean"]) == (2, 0.5)
    assert rows["action_space=absolute"]["n_seeds"] == 1
