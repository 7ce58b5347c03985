"""Optimiser and learning-rate schedule from a policy's config (the trainer's only policy-specific inputs)."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from models.base import PolicyBase, PolicyConfig


def make_optimizer(policy: PolicyBase) -> torch.optim.Optimizer:
    """Adam or AdamW over the trainable parameters (EMA copies are frozen and left out)."""
    cfg = policy.cfg
    params = [p for p in policy.parameters() if p.requires_grad]
    cls = torch.optim.AdamW if cfg.optimizer == "adamw" else torch.optim.Adam
    return cls(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)


def lr_lambda(cfg: PolicyConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier for ``torch.optim.lr_scheduler.LambdaLR``: linear warm-up, then constant or cosine to 0."""
    warmup = cfg.lr_warmup_steps

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        if cfg.lr_schedule == "constant":
            return 1.0
        progress = min(1.0, (step - warmup) / max(1, total_steps - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor
