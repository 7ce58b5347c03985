"""Gaussian-mixture action head (robomimic's GMM actor): K diagonal Gaussians with learned weights.

Parameterisation: means ``tanh``-squashed into (-1, 1), scales ``softplus(.) + min_std``, free mixture logits.
At evaluation robomimic replaces every scale with 1e-4 ("low-noise eval"): a mode is still drawn from the
mixture weights, but the action is (nearly) that mode's mean.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

GMM_SAMPLE_MODES = ("sample", "low_noise", "argmax")
LOW_NOISE_STD = 1e-4


def gmm_log_prob(means: torch.Tensor, scales: torch.Tensor, logits: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Log-density of ``x [..., A]`` under the mixture ``means, scales [..., K, A]``, ``logits [..., K]``.

    ``log p(x) = logsumexp_k( log_softmax(logits)_k + sum_a log N(x_a; mu_ka, s_ka) )``; returns ``[...]``.
    """
    z = (x.unsqueeze(-2) - means) / scales
    component = -0.5 * z.square() - scales.log() - 0.5 * math.log(2.0 * math.pi)
    return torch.logsumexp(F.log_softmax(logits, dim=-1) + component.sum(-1), dim=-1)


def gmm_sample(
    means: torch.Tensor,
    scales: torch.Tensor,
    logits: torch.Tensor,
    mode: str = "sample",
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Draw ``[..., A]`` from the mixture.

    ``mode``: ``"sample"`` (the learned scales), ``"low_noise"`` (scales 1e-4, robomimic's eval) or
    ``"argmax"`` (the mean of the most probable component; deterministic).
    """
    if mode not in GMM_SAMPLE_MODES:
        raise ValueError(f"GMM sample mode must be one of {list(GMM_SAMPLE_MODES)}, got {mode!r}")
    if mode == "argmax":
        k = logits.argmax(-1)
    else:
        probs = F.softmax(logits.reshape(-1, logits.shape[-1]), dim=-1)
        k = torch.multinomial(probs, 1, generator=generator).reshape(logits.shape[:-1])
    index = k[..., None, None].expand(*k.shape, 1, means.shape[-1])
    mean = means.gather(-2, index).squeeze(-2)
    if mode == "argmax":
        return mean
    std = torch.full_like(mean, LOW_NOISE_STD) if mode == "low_noise" else scales.gather(-2, index).squeeze(-2)
    noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    return mean + std * noise


class GMMHead(nn.Module):
    """features ``[..., F]`` -> mixture over actions ``[..., A]``; loss is the mean negative log-likelihood.

    Args:
        in_dim: feature size ``F``.
        action_dim: ``A``.
        num_modes: ``K`` (robomimic: 5).
        min_std: added to the softplus scales (robomimic: 1e-4).
    """

    def __init__(self, in_dim: int, action_dim: int, num_modes: int = 5, min_std: float = 1e-4) -> None:
        super().__init__()
        self.action_dim = action_dim
        self.num_modes = num_modes
        self.min_std = min_std
        self.proj = nn.Linear(in_dim, num_modes * (2 * action_dim + 1))

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns ``means [..., K, A]`` in (-1, 1), ``scales [..., K, A]`` > min_std, ``logits [..., K]``."""
        k, a = self.num_modes, self.action_dim
        out = self.proj(features)
        means, scales, logits = out.split([k * a, k * a, k], dim=-1)
        means = torch.tanh(means).unflatten(-1, (k, a))
        scales = (F.softplus(scales) + self.min_std).unflatten(-1, (k, a))
        return means, scales, logits

    def log_prob(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``features [..., F]``, ``actions [..., A]`` -> ``[...]``."""
        return gmm_log_prob(*self(features), actions)

    def loss(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return -self.log_prob(features, actions).mean()

    def predict(
        self, features: torch.Tensor, mode: str = "low_noise", generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """``features [..., F]`` -> actions ``[..., A]`` drawn with :func:`gmm_sample` ``mode``."""
        return gmm_sample(*self(features), mode=mode, generator=generator)
