"""Exponential moving average of a network's weights, used for inference (Diffusion Policy).

Decay warm-up as in diffusion_policy's ``EMAModel``: after ``n`` updates (counted from ``update_after_step``)
``decay = clamp(1 - (1 + n / inv_gamma) ** -power, min_decay, max_decay)``, and 0 for the first update, so the
average starts as a copy and forgets the random initialisation quickly. With ``power = 0.75`` the decay
reaches 0.999 after about 10k updates and saturates at ``max_decay = 0.9999`` after about 215k.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA(nn.Module):
    """Holds ``self.model``, a frozen copy of the tracked network, saved in this module's state_dict."""

    def __init__(
        self,
        model: nn.Module,
        power: float = 0.75,
        inv_gamma: float = 1.0,
        min_decay: float = 0.0,
        max_decay: float = 0.9999,
        update_after_step: int = 0,
    ) -> None:
        super().__init__()
        self.model = copy.deepcopy(model).requires_grad_(False).eval()
        self.power = power
        self.inv_gamma = inv_gamma
        self.min_decay = min_decay
        self.max_decay = max_decay
        self.update_after_step = update_after_step
        self.register_buffer("num_updates", torch.tensor(0, dtype=torch.long))

    def decay(self) -> float:
        """Decay the next :meth:`update` will use."""
        n = int(self.num_updates) - self.update_after_step
        if n <= 0:
            return 0.0
        value = 1.0 - (1.0 + n / self.inv_gamma) ** -self.power
        return min(max(value, self.min_decay), self.max_decay)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """``ema = decay * ema + (1 - decay) * param`` for every parameter; buffers are copied."""
        weight = 1.0 - self.decay()
        for ema_p, p in zip(self.model.parameters(), model.parameters(), strict=True):
            ema_p.lerp_(p.detach(), weight)
        for ema_b, b in zip(self.model.buffers(), model.buffers(), strict=True):
            ema_b.copy_(b)
        self.num_updates += 1

    def train(self, mode: bool = True) -> EMA:
        super().train(mode)
        self.model.eval()  # the average is only ever used for inference
        return self
