"""Training pipeline: dataset windows, a few steps of every policy, checkpoints, rollouts and the CLI."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from mgtorch.errors import ConfigError, DatasetError
from mgtorch.training.dataset import SequenceDataset
from mgtorch.training.precision import autocast, resolve_precision
from mgtorch.training.state import batches_per_epoch, epoch_batches
from mgtorch.training.trainer import DataConfig, PolicySelect, TrainConfig, train
from models.checkpoint import load_policy
from models.registry import POLICIES, make_config
from tests.training_runs import records, tiny_cfg

REPO = Path(__file__).resolve().parents[1]
SMALL = {"diffusion": {"down_dims": [32, 64], "diffusion_step_embed_dim": 32, "num_inference_steps": 2,
                       "lr_warmup_steps": 0}}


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
    # by convention: the dataset generate.py writes for the same task, variant, perturbation and adapt
    cfg = TrainConfig(steps=1, out=str(tmp_path / "run"))
    cfg.task.name, cfg.task.variant, cfg.task.perturb, cfg.data.adapt = "square", "D2", "dynamic", "dmp"
    assert cfg.data_path() == Path("data/generated/square_D2_dmp_dynamic/demo.hdf5")
    assert dataclasses.replace(cfg, out="").out_dir() == Path("data/runs/square_D2_dmp_dynamic_bc_rnn_seed0")
    if not cfg.data_path().exists():
        with pytest.raises(DatasetError, match=r"`python generate\.py task=square task\.variant=D2 adapt=dmp "
                                               r"task\.perturb=dynamic`"):
            train(cfg)
    with pytest.raises(ConfigError, match="data.adapt must be one of .*dmp.*replay.*transform"):
        TrainConfig(data=DataConfig(adapt="warp"))


@pytest.mark.parametrize("name", sorted(n for n in POLICIES if not hasattr(make_config(n), "cameras")))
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


def test_cli_trains_and_evaluates(demo_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli"
    base = [sys.executable, str(REPO / "train.py"), "policy=bc", f"hydra.run.dir={tmp_path / 'hydra'}"]
    run = subprocess.run([*base, f"data.path={demo_file}", "steps=5", "batch_size=8", "eval_episodes=1",
                          "eval_horizon=10", "task.perturb=dynamic", f"out={out}"], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    # 10 control steps (half a second) cannot grasp, lift and place a cube, whatever 5 steps of training learned
    assert records[-1]["step"] == 5 and records[-1]["success_rate"] == 0.0
    assert (out / "last.pt").is_file() and (out / "best.pt").is_file()
    trained_on = {"name": "stack", "variant": "D0", "perturb": "dynamic"}
    for ckpt in ("best.pt", "last.pt"):  # each checkpoint records the task it was trained and evaluated in
        assert load_policy(out / ckpt)[1]["extra"]["task"] == trained_on

    def evaluate(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*base, "mode=eval", f"ckpt={out / 'best.pt'}", "eval_episodes=1", *args], cwd=REPO,
                              capture_output=True, text=True, timeout=120)

    ev = evaluate()  # no task or horizon on the command line: the checkpoint's own (defaults: none, the task's)
    assert ev.returncode == 0, ev.stderr
    result = json.loads(ev.stdout.strip().splitlines()[-1])
    assert result["success_rate"] == 0.0  # the checkpoint's 10-step horizon again: too short to stack
    assert (result["task"], result["variant"], result["perturb"], result["eval_horizon"]) == (
        "stack", "D0", "dynamic", 10)
    ev = evaluate("task.perturb=none", "eval_horizon=7")  # fields set on the command line win
    assert ev.returncode == 0, ev.stderr
    result = json.loads(ev.stdout.strip().splitlines()[-1])
    assert (result["perturb"], result["eval_horizon"]) == ("none", 7)
    ev = evaluate("++policy.overrides.gmm_eval_mode=sample")  # an inference setting the checkpoint did not use
    assert ev.returncode == 0, ev.stderr
    assert json.loads(ev.stdout.strip().splitlines()[-1])["inference"] == {"gmm_eval_mode": "sample"}
    ev = evaluate("++policy.overrides.hidden_dims=[8]")  # the network's shape is the checkpoint's
    assert ev.returncode == 2 and "are fixed by the trained checkpoint" in ev.stderr, ev.stderr
    ev = evaluate("task=square")  # another task: Square's observations do not fit a Stack policy
    assert ev.returncode == 2 and "takes 32-dim observations but square D0 gives 29-dim" in ev.stderr, ev.stderr
    bad = subprocess.run([*base, "+nonsense=1"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "nonsense" in bad.stderr


def test_checkpoint_task_takes_the_recorded_task_unless_the_command_line_sets_it() -> None:
    from mgtorch.envs.config import TaskConfig
    from mgtorch.training.checkpoint_eval import checkpoint_task

    cfg = TrainConfig(task=TaskConfig(name="stack", variant="D2", perturb="none"))
    meta = {"extra": {"task": {"name": "square", "variant": "D1", "perturb": "dynamic"}}}
    assert checkpoint_task(cfg, meta) == TaskConfig("square", "D1", "dynamic")
    assert checkpoint_task(cfg, meta, {"task.variant", "steps"}) == TaskConfig("square", "D2", "dynamic")
    assert checkpoint_task(cfg, meta, {"task"}) == cfg.task  # task=... names the whole task
    assert checkpoint_task(cfg, {"extra": {"step": 3}}) == cfg.task  # a checkpoint from before tasks were recorded


def test_checkpoint_horizon_takes_the_recorded_horizon_unless_the_command_line_sets_it() -> None:
    from mgtorch.training.checkpoint_eval import checkpoint_horizon

    cfg = TrainConfig(eval_horizon=50)
    assert checkpoint_horizon(cfg, {"extra": {"eval_horizon": 120}}) == 120
    assert checkpoint_horizon(cfg, {"extra": {"eval_horizon": 0}}) == 0  # scored at the task's own horizon
    assert checkpoint_horizon(cfg, {"extra": {"eval_horizon": 120}}, {"eval_horizon"}) == 50
    assert checkpoint_horizon(cfg, {"extra": {"step": 3}}) == 50  # from before horizons were recorded


# --- resume, wandb --------------------------------------------------------------------------------------------
class Killed(Exception):
    """Stands in for SIGKILL: raised from on_step, so nothing after that step runs."""


def kill_at(step: int) -> Callable[[int], None]:
    def on_step(s: int) -> None:
        if s == step:
            raise Killed
    return on_step


def test_short_chunks_on_demos_without_a_success_hold_warn(demo_file: Path, tmp_path: Path) -> None:
    unheld = tmp_path / "hold0.hdf5"
    shutil.copyfile(demo_file, unheld)
    with h5py.File(unheld, "a") as f:
        assert int(f["data"].attrs["success_hold_steps"]) == 10  # what the recorder wrote
        f["data"].attrs["success_hold_steps"] = 0
    with pytest.warns(UserWarning, match=r"success_hold_steps=0 .*n_action_steps=4 per chunk.*n_action_steps=8$"):
        train(tiny_cfg("diffusion", unheld, tmp_path / "short", steps=2))
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*success_hold_steps")
        train(tiny_cfg("diffusion", demo_file, tmp_path / "held", steps=2))  # the recorder's default hold
        cfg = tiny_cfg("diffusion", unheld, tmp_path / "long", steps=2)
        cfg.policy.overrides.update(horizon=16, n_action_steps=8)
        train(cfg)
        train(tiny_cfg("bc_rnn", unheld, tmp_path / "rnn", steps=2))  # acts every step: no chunks


def test_validation_loss_is_the_held_out_loss(demo_file: Path, tmp_path: Path) -> None:
    """The logged valid_loss is the loss of the saved weights on the held-out demo's windows (bc: no noise)."""
    summary = train(tiny_cfg("bc", demo_file, tmp_path / "bc", steps=4, eval_every=2))
    logged = {r["step"]: r["valid_loss"] for r in records(tmp_path / "bc") if "valid_loss" in r}
    assert sorted(logged) == [2, 4] and summary["valid_loss"] == logged[4]
    train_set, valid = (SequenceDataset(demo_file, seq_len=1, split=s) for s in ("train", "valid"))
    assert valid.demo_names == ["demo_2"] and "demo_2" not in train_set.demo_names  # the last of 3 demos
    policy, _ = load_policy(summary["last"])
    batch = {"obs": torch.from_numpy(np.stack([valid.window(i)[0] for i in range(len(valid))])),
             "actions": torch.from_numpy(np.stack([valid.window(i)[1] for i in range(len(valid))]))}
    with torch.no_grad(), autocast(summary["precision"]):  # as the run computed it (auto: bf16 on AMX CPUs)
        assert logged[4] == pytest.approx(float(policy.compute_loss(batch)["loss"]), rel=1e-5)
    assert logged[2] != logged[4]


def test_validation_leaves_the_training_noise_alone(demo_file: Path, tmp_path: Path) -> None:
    """Diffusion's loss draws noise; validating every step must not shift the training stream."""
    every = train(tiny_cfg("diffusion", demo_file, tmp_path / "every", steps=6, eval_every=1))
    end = train(tiny_cfg("diffusion", demo_file, tmp_path / "end", steps=6, eval_every=0))
    assert len([r for r in records(tmp_path / "every") if "valid_loss" in r]) == 6
    a, b = load_policy(every["last"])[0].state_dict(), load_policy(end["last"])[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert every["valid_loss"] == end["valid_loss"]  # the same held-out noise at every evaluation


def test_epoch_batches_are_seeded_permutations() -> None:
    a = epoch_batches(10, 4, seed=0, epoch=0)
    assert len(a) == batches_per_epoch(10, 4) == 2 and all(len(b) == 4 for b in a)  # short last batch dropped
    assert len(set(sum(a, []))) == 8
    assert a == epoch_batches(10, 4, seed=0, epoch=0)
    assert a != epoch_batches(10, 4, seed=0, epoch=1) and a != epoch_batches(10, 4, seed=1, epoch=0)
    assert sorted(sum(epoch_batches(3, 4, seed=0, epoch=0), [])) == [0, 1, 2]  # one short batch is kept


@pytest.mark.parametrize("name", ["bc_rnn", "diffusion"])
def test_resume_after_kill_is_bit_identical(name: str, demo_file: Path, tmp_path: Path) -> None:
    evals = {"eval_every": 6, "eval_episodes": 1, "eval_horizon": 5} if name == "bc_rnn" else {}
    straight = train(tiny_cfg(name, demo_file, tmp_path / "straight", **evals))
    # 2 batches per epoch; checkpoints at 3, 6, 9 (mid-epoch); steps 10 and 11 are logged, then the process dies
    with pytest.raises(Killed):
        train(tiny_cfg(name, demo_file, tmp_path / "killed", ckpt_every=3, **evals), on_step=kill_at(11))
    assert [r["step"] for r in records(tmp_path / "killed")] == list(range(1, 12))
    assert torch.load(tmp_path / "killed" / "last.pt", weights_only=True)["extra"]["step"] == 9
    resumed = train(tiny_cfg(name, demo_file, tmp_path / "killed", resume=True, **evals))
    assert resumed["steps"] == straight["steps"] == 12
    assert resumed["best_success_rate"] == straight["best_success_rate"]

    def strip(rs: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if k != "time_s"} for r in rs]

    assert strip(records(tmp_path / "killed")) == strip(records(tmp_path / "straight"))  # no step twice
    a, b = (torch.load(tmp_path / run / "last.pt", weights_only=True) for run in ("straight", "killed"))
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for key in a["state_dict"]:
        assert torch.equal(a["state_dict"][key], b["state_dict"][key]), key
    if name == "diffusion":
        assert any(k.startswith("ema.model.") for k in a["state_dict"])
        assert int(a["state_dict"]["ema.num_updates"]) == 12
    sa, sb = a["extra"]["train_state"], b["extra"]["train_state"]
    assert sa["scheduler"] == sb["scheduler"]
    assert sa["optimizer"]["param_groups"] == sb["optimizer"]["param_groups"]
    for i, slots in sa["optimizer"]["state"].items():
        for slot, value in slots.items():
            assert torch.equal(value, sb["optimizer"]["state"][i][slot]), (i, slot)
    assert torch.equal(sa["rng"]["torch"], sb["rng"]["torch"])
    policy, meta = load_policy(tmp_path / "killed" / "last.pt")  # still a plain policy checkpoint
    assert meta["name"] == name and meta["extra"]["step"] == 12


def test_resume_checks_the_run(demo_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = train(tiny_cfg("bc", demo_file, out, steps=3))
    with pytest.raises(ConfigError, match="resume=true"):
        train(tiny_cfg("bc", demo_file, out, steps=3))
    again = train(tiny_cfg("bc", demo_file, out, steps=3, resume=True))  # finished: nothing left to do
    assert again["steps"] == 3 and again["loss"] == first["loss"] and len(records(out)) == 3
    other = tiny_cfg("bc", demo_file, out, resume=True)
    other.policy.overrides["hidden_dims"] = [16]
    with pytest.raises(ConfigError, match=r"policy_config\.hidden_dims: \[32\] there, \[16\] here"):
        train(other)
    copy = tmp_path / "copy.hdf5"
    copy.write_bytes(demo_file.read_bytes())
    with pytest.raises(ConfigError, match="data: .*another out="):
        train(tiny_cfg("bc", copy, out, resume=True))
    with pytest.raises(ConfigError, match="policy: 'bc' there, 'bc_rnn' here"):
        train(tiny_cfg("bc_rnn", demo_file, out, resume=True))
    longer = train(tiny_cfg("bc", demo_file, out, steps=5, resume=True))  # a finished run can be extended
    assert longer["steps"] == 5 and [r["step"] for r in records(out)] == [1, 2, 3, 4, 5]


# --- videos ---------------------------------------------------------------------------------------------------
def test_eval_writes_rollout_videos(demo_file: Path, tmp_path: Path) -> None:
    from mgtorch.render import offscreen_available

    ok, why = offscreen_available()
    if not ok:
        pytest.skip(f"no offscreen GL here ({why})")
    import imageio.v2 as imageio

    out = tmp_path / "run"
    train(tiny_cfg("bc", demo_file, out, steps=2))
    base = [sys.executable, str(REPO / "train.py"), f"hydra.run.dir={tmp_path / 'hydra'}"]
    ev = subprocess.run([*base, "mode=eval", f"ckpt={out / 'best.pt'}", "eval_episodes=2", "eval_horizon=6",
                         "videos=1"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    result = json.loads(ev.stdout.strip().splitlines()[-1])
    videos = sorted(Path(result["videos"]).glob("*.mp4"))
    assert [v.name for v in videos] == ["best_ep0_fail.mp4"]  # only the first episode; 6 steps cannot succeed
    frames = list(imageio.get_reader(videos[0], format="FFMPEG").iter_data())  # its len() is inf
    assert len(frames) == 7 and frames[0].shape == (240, 320, 3)  # the reset frame plus one per step


# --- precision ------------------------------------------------------------------------------------------------
def test_bf16_training_learns_and_bad_precision_is_named(demo_file: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="precision must be one of.*bf16"):
        TrainConfig(precision="fp8")
    out = tmp_path / "bf16"
    summary = train(tiny_cfg("bc_rnn", demo_file, out, steps=30, precision="bf16", batch_size=16))
    losses = [r["loss"] for r in records(out)]
    assert summary["loss_finite"] and np.mean(losses[-5:]) < np.mean(losses[:5])
    _, meta = load_policy(out / "last.pt")
    weights = torch.load(out / "last.pt", weights_only=True)["state_dict"]
    assert all(w.dtype != torch.bfloat16 for w in weights.values())  # the weights stay fp32


def test_auto_precision_follows_the_cpus_bfloat16_flags() -> None:
    """The default (`auto`) trains in bf16 exactly where /proc/cpuinfo lists native bfloat16 (AMX or AVX512-BF16),
    and a summary would record what ran, never `auto`; explicit choices are kept."""
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.exists():
        pytest.skip("no /proc/cpuinfo to read the CPU flags from")
    flags = set(re.search(r"^flags\s*:(.*)$", cpuinfo.read_text(), re.M).group(1).split())
    expected = "bf16" if flags & {"amx_bf16", "avx512_bf16"} else "fp32"
    assert resolve_precision(TrainConfig().precision) == expected
    assert (TrainConfig(precision="fp32").precision, TrainConfig(precision="bf16").precision) == ("fp32", "bf16")


def test_absolute_action_space_trains_on_the_controller_targets(demo_file: Path, tmp_path: Path) -> None:
    import h5py

    ds = SequenceDataset(demo_file, seq_len=16, pad_before=1, pad_after=7, split="all", action_space="absolute")
    with h5py.File(demo_file) as f:
        target = f["data/demo_0/datagen_info/target_pose"][:]
        gripper = f["data/demo_0/actions"][:, 6]
    assert ds.action_dim == 10
    assert np.allclose(ds.actions[0][:, :3], target[:, :3, 3], atol=1e-6)
    assert np.allclose(ds.actions[0][:, 3:9], np.concatenate([target[:, :3, 0], target[:, :3, 1]], 1), atol=1e-6)
    assert np.array_equal(ds.actions[0][:, 9], gripper.astype(np.float32))
    cfg = TrainConfig(policy=PolicySelect("diffusion", {**SMALL["diffusion"], "action_space": "absolute"}), steps=4,
                      batch_size=8, eval_every=0, eval_episodes=1, eval_horizon=5, out=str(tmp_path / "abs"))
    cfg.data.path = str(demo_file)
    summary = train(cfg)
    policy, meta = load_policy(summary["last"])
    assert meta["config"]["action_space"] == "absolute"
    policy.reset()
    assert policy.act(torch.from_numpy(ds.obs[0][:2])).shape == (2, 10)
    with pytest.raises(ConfigError, match=r"action_space must be one of \['delta', 'absolute'\]"):
        make_config("bc", {"action_space": "joint"})
    with pytest.raises(ConfigError, match="action_norm must be min_max with action_space=absolute"):
        make_config("bc", {"action_space": "absolute", "action_norm": "identity"})
    bare = tmp_path / "no_datagen_info.hdf5"  # e.g. a robomimic file recorded without datagen_info
    bare.write_bytes(demo_file.read_bytes())
    with h5py.File(bare, "a") as f:
        for name in f["data"]:
            del f["data"][name]["datagen_info"]
    with pytest.raises(DatasetError, match="no datagen_info/target_pose.*train it with action_space=delta"):
        SequenceDataset(bare, action_space="absolute")
    assert SequenceDataset(bare).action_dim == 7
