"""Tiny training runs shared by the test modules (not a test module itself)."""

from __future__ import annotations

import json
from pathlib import Path

from mgtorch.training.trainer import PolicySelect, TrainConfig

TINY = {"bc": {"hidden_dims": [32]},
        "bc_rnn": {"rnn_hidden_dim": 16, "gmm_num_modes": 2, "seq_len": 4, "lr_schedule": "cosine",
                   "lr_warmup_steps": 3},
        "diffusion": {"down_dims": [16, 32], "diffusion_step_embed_dim": 16, "n_groups": 4, "horizon": 8,
                      "n_action_steps": 4, "num_inference_steps": 2, "lr_warmup_steps": 3}}


def tiny_cfg(name: str, data: Path, out: Path, **kwargs: object) -> TrainConfig:
    values = {"steps": 12, "batch_size": 64, "eval_every": 0, "eval_episodes": 0, "ckpt_every": 4, "log_every": 1,
              "wandb": "disabled", **kwargs}
    cfg = TrainConfig(policy=PolicySelect(name, dict(TINY[name])), out=str(out), **values)  # type: ignore[arg-type]
    cfg.data.path = str(data)
    return cfg


def records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
