"""Train a registered policy on a generated dataset and evaluate it by closed-loop rollouts."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from mgtorch.datagen.config import TaskConfig
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError
from mgtorch.training.dataset import DEFAULT_OBS_KEYS, SequenceDataset, obs_vector
from models.base import PolicyBase
from models.checkpoint import load_policy, save_policy
from models.optim import lr_lambda, make_optimizer
from models.registry import get_spec, make_config, make_policy


@dataclass
class DataConfig:
    path: str = ""  # "" -> data/generated/<task>_<variant>_transform/demo.hdf5


@dataclass
class PolicySelect:
    name: str = "bc_rnn"
    overrides: dict[str, Any] = field(default_factory=dict)  # fields of the policy's config


@dataclass
class TrainConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    policy: PolicySelect = field(default_factory=PolicySelect)
    data: DataConfig = field(default_factory=DataConfig)
    mode: str = "train"  # train | eval
    ckpt: str = ""  # mode=eval: checkpoint to roll out
    steps: int = 2000
    batch_size: int = 64
    eval_every: int = 500  # 0: evaluate only at the end
    eval_episodes: int = 10
    eval_horizon: int = 0  # 0: the task's horizon
    seed: int = 0
    out: str = ""  # "" -> data/runs/<task>_<variant>_<policy>_seed<seed>
    wandb: str = "disabled"

    def __post_init__(self) -> None:
        if self.mode not in ("train", "eval"):
            raise ConfigError(f"mode must be train or eval, got {self.mode!r}")
        if self.mode == "eval" and not self.ckpt:
            raise ConfigError("mode=eval needs ckpt=<path to a .pt checkpoint>")
        for name, low in (("steps", 1), ("batch_size", 1), ("eval_every", 0), ("eval_episodes", 0),
                          ("eval_horizon", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.wandb != "disabled":
            raise ConfigError(f"wandb={self.wandb!r} is not supported here; only 'disabled'")
        get_spec(self.policy.name)  # unknown policy fails at start-up

    def data_path(self) -> Path:
        return Path(self.data.path or f"data/generated/{self.task.name}_{self.task.variant}_transform/demo.hdf5")

    def out_dir(self) -> Path:
        return Path(self.out or f"data/runs/{self.task.name}_{self.task.variant}_{self.policy.name}_seed{self.seed}")


@torch.no_grad()
def evaluate(policy: PolicyBase, task: str, variant: str, episodes: int, horizon: int = 0, seed: int = 0,
             obs_keys: tuple[str, ...] = DEFAULT_OBS_KEYS) -> float:
    """Success rate of ``policy`` over ``episodes`` rollouts (episode i reset with seed ``seed + i``)."""
    if episodes < 1:
        return 0.0
    env = ManipulationEnv(task=task, variant=variant)
    horizon = horizon or env.task.horizon
    was_training = policy.training
    policy.eval()
    generator = torch.Generator().manual_seed(seed)
    successes = 0
    for i in range(episodes):
        obs = env.reset(seed=seed + i)
        policy.reset()
        for _ in range(horizon):
            x = torch.from_numpy(obs_vector(obs, obs_keys))[None]
            action = policy.act(x, generator=generator)[0].cpu().numpy().astype(np.float64)
            obs, _, done, info = env.step(np.clip(action, -1.0, 1.0))
            if info.get("success"):
                successes += 1
                break
            if done:
                break
    policy.train(was_training)
    return successes / episodes


def _log(f: Any, record: dict[str, Any]) -> None:
    f.write(json.dumps(record) + "\n")
    f.flush()


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train ``cfg.policy`` on the dataset; returns a summary (final loss, best success rate, paths)."""
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    pcfg = make_config(cfg.policy.name, dict(cfg.policy.overrides))
    dataset = SequenceDataset(cfg.data_path(), seq_len=pcfg.seq_len, pad_before=pcfg.pad_before,
                              pad_after=pcfg.pad_after, split="train")
    policy = make_policy(cfg.policy.name, pcfg, dataset.obs_dim, dataset.action_dim)
    policy.fit_normalizers(*dataset.all_steps())
    policy.train()
    optimizer = make_optimizer(policy)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(pcfg, cfg.steps))
    loader = DataLoader(dataset, batch_size=cfg.batch_size, shuffle=True, drop_last=len(dataset) > cfg.batch_size,
                        num_workers=0, generator=torch.Generator().manual_seed(cfg.seed))
    out = cfg.out_dir()
    out.mkdir(parents=True, exist_ok=True)
    best_rate, last_loss, last_rate = -1.0, float("nan"), None
    start = time.time()
    step = 0
    with open(out / "metrics.jsonl", "w") as f:
        while step < cfg.steps:
            for batch in loader:
                loss = policy.compute_loss(batch)["loss"]
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"loss became {loss.item()} at step {step}")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                scheduler.step()
                policy.after_optimizer_step()
                step += 1
                last_loss = float(loss.item())
                record: dict[str, Any] = {"step": step, "loss": last_loss, "lr": scheduler.get_last_lr()[0]}
                final = step >= cfg.steps
                if cfg.eval_episodes and ((cfg.eval_every and step % cfg.eval_every == 0) or final):
                    last_rate = evaluate(policy, cfg.task.name, cfg.task.variant, cfg.eval_episodes,
                                         cfg.eval_horizon, seed=10_000 + cfg.seed)
                    record["success_rate"] = last_rate
                    if last_rate > best_rate:
                        best_rate = last_rate
                        save_policy(out / "best.pt", cfg.policy.name, pcfg, policy,
                                    {"step": step, "success_rate": last_rate})
                if step % 50 == 0 or final or "success_rate" in record:
                    record["time_s"] = round(time.time() - start, 2)
                    _log(f, record)
                if final:
                    break
    save_policy(out / "last.pt", cfg.policy.name, pcfg, policy, {"step": step, "loss": last_loss})
    if best_rate < 0:  # no evaluation ran: best is last
        save_policy(out / "best.pt", cfg.policy.name, pcfg, policy, {"step": step, "loss": last_loss})
    return {"steps": step, "loss": last_loss, "loss_finite": math.isfinite(last_loss),
            "success_rate": last_rate, "best_success_rate": best_rate if best_rate >= 0 else None,
            "out": str(out), "last": str(out / "last.pt"), "best": str(out / "best.pt")}


def evaluate_checkpoint(cfg: TrainConfig) -> dict[str, Any]:
    policy, meta = load_policy(cfg.ckpt)
    rate = evaluate(policy, cfg.task.name, cfg.task.variant, max(1, cfg.eval_episodes), cfg.eval_horizon,
                    seed=10_000 + cfg.seed)
    return {"ckpt": cfg.ckpt, "policy": meta["name"], "episodes": max(1, cfg.eval_episodes), "success_rate": rate}
