"""Building blocks shared by the BC policies: an MLP backbone and interchangeable action heads.

An action head maps backbone features ``[..., F]`` to actions ``[..., A]`` in [-1, 1] and owns its loss:
``loss(features, actions) -> scalar`` and ``predict(features, mode, generator) -> actions``. Swapping the
head (``"deterministic"`` or ``"gmm"``) is how BC becomes BC-GMM; no subclass per variant.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from models.base import PolicyConfig, check_choice, check_float, check_int
from models.gmm import GMM_SAMPLE_MODES, GMMHead

HEADS = ("deterministic", "gmm")


def mlp(in_dim: int, hidden: Sequence[int], activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """``Linear -> activation`` per hidden size; output size ``hidden[-1]`` (or ``in_dim`` if empty)."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), activation()]
        in_dim = width
    return nn.Sequential(*layers)


class DeterministicHead(nn.Module):
    """``Linear -> tanh``; trained with mean squared error (robomimic BC's l2 loss)."""

    def __init__(self, in_dim: int, action_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(in_dim, action_dim)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.proj(features))

    def loss(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return F.mse_loss(self(features), actions)

    def predict(
        self, features: torch.Tensor, mode: str = "argmax", generator: torch.Generator | None = None
    ) -> torch.Tensor:
        del mode, generator  # a deterministic head has one answer
        return self(features)


def make_head(kind: str, in_dim: int, action_dim: int, num_modes: int, min_std: float) -> nn.Module:
    """``kind`` in :data:`HEADS`; the GMM arguments are ignored by the deterministic head."""
    if kind == "gmm":
        return GMMHead(in_dim, action_dim, num_modes=num_modes, min_std=min_std)
    return DeterministicHead(in_dim, action_dim)


@dataclasses.dataclass
class HeadConfig(PolicyConfig):
    """The action-head fields the BC configs share: ``head`` and, for a GMM head, its modes and evaluation."""

    INFERENCE_FIELDS: ClassVar[tuple[str, ...]] = ("gmm_eval_mode",)

    head: str = "gmm"
    gmm_num_modes: int = 5
    gmm_min_std: float = 1e-4
    gmm_eval_mode: str = "low_noise"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice(self, "head", HEADS)
        check_int(self, "gmm_num_modes")
        check_float(self, "gmm_min_std", 0.0, 1.0, low_open=True)
        check_choice(self, "gmm_eval_mode", GMM_SAMPLE_MODES)
