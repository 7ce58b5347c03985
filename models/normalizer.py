"""Per-dimension affine normaliser fitted on a dataset tensor; its statistics are state_dict buffers."""

from __future__ import annotations

import torch
from torch import nn

from mgtorch.errors import ConfigError, DatasetError

NORM_MODES = ("min_max", "mean_std", "identity")


class Normalizer(nn.Module):
    """``normalize(x) = x * scale + offset`` per feature dimension, fitted once on the dataset.

    Modes:
        ``min_max``  -- maps ``[min, max]`` to ``[-1, 1]``; a constant dimension maps to 0.
        ``mean_std`` -- ``(x - mean) / std``; a constant dimension (std < eps) keeps unit scale.
        ``identity`` -- leaves the data as it is (``fit`` only records that it ran).
    Until ``fit`` is called a normaliser is the identity (``fitted`` is False).

    Args:
        dim: feature dimension ``D``; inputs are ``[..., D]``.
        mode: one of :data:`NORM_MODES`.
        eps: ranges / stds below this count as constant.
    """

    def __init__(self, dim: int, mode: str = "min_max", eps: float = 1e-6) -> None:
        super().__init__()
        if mode not in NORM_MODES:
            raise ConfigError(f"normaliser mode must be one of {list(NORM_MODES)}, got {mode!r}")
        self.dim = dim
        self.mode = mode
        self.eps = eps
        self.register_buffer("scale", torch.ones(dim))
        self.register_buffer("offset", torch.zeros(dim))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> Normalizer:
        """Fit on ``data [..., D]`` (all leading dimensions are samples); returns ``self``."""
        if data.shape[-1] != self.dim:
            raise DatasetError(f"normaliser expects [..., {self.dim}] data, got {list(data.shape)}")
        x = data.reshape(-1, self.dim).to(torch.float64)
        if x.shape[0] == 0:
            raise DatasetError(f"cannot fit a normaliser on no samples ({list(data.shape)}); give it a dataset "
                               f"split that holds at least one step")
        finite = torch.isfinite(x)
        if not finite.all():
            sample, feature = (int(i) for i in (~finite).nonzero()[0])
            raise DatasetError(f"cannot fit a normaliser on non-finite data ({x[sample, feature].item()} at sample "
                               f"{sample}, feature {feature} of {self.dim}); load the data with "
                               f"mgtorch.training.dataset.SequenceDataset, which names the demo and key holding it")
        scale = torch.ones(self.dim, dtype=torch.float64)
        offset = torch.zeros(self.dim, dtype=torch.float64)
        if self.mode == "min_max":
            low, high = x.min(0).values, x.max(0).values
            span = high - low
            const = span < self.eps
            scale = torch.where(const, 1.0, 2.0 / span.clamp_min(self.eps))
            center = (high + low) / 2
            offset = -center * scale
        elif self.mode == "mean_std":
            mean, std = x.mean(0), x.std(0, unbiased=False)
            scale = torch.where(std < self.eps, 1.0, 1.0 / std.clamp_min(self.eps))
            offset = -mean * scale
        self.scale.copy_(scale)
        self.offset.copy_(offset)
        self.fitted.fill_(True)
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``x [..., D]`` raw -> normalised, same shape."""
        return x * self.scale + self.offset

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        """``y [..., D]`` normalised -> raw, same shape (exact inverse of :meth:`normalize`)."""
        return (y - self.offset) / self.scale

    def extra_repr(self) -> str:
        return f"dim={self.dim}, mode={self.mode!r}"
