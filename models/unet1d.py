"""1-D temporal U-Net with FiLM conditioning, the noise-prediction network of Diffusion Policy (CNN variant).

Input ``[B, T, A]`` action sequences, convolved over time with ``A`` as channels. Every residual block is
modulated (per-channel scale and bias, FiLM) by ``cond = [diffusion-step embedding, global condition]``; the
global condition is the flattened observation history. Levels halve ``T`` (``len(down_dims) - 1`` times), so
``T`` must be divisible by ``2 ** (len(down_dims) - 1)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

# Input channels from which a "same" convolution trains as one im2col matrix product (see GemmConv1d).
GEMM_MIN_CHANNELS = 512


class SinusoidalEmbedding(nn.Module):
    """Diffusion step ``t [B]`` -> ``[B, dim]`` (sin half, cos half; geometric frequencies 1 .. 1/10000)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / max(half - 1, 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        angles = t.to(self.freqs.dtype)[:, None] * self.freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class GemmConv1d(nn.Conv1d):
    """A stride-1, odd-kernel, "same" ``nn.Conv1d`` (same parameters and state_dict) that, when training a wide
    layer, runs as one matrix product over im2col columns: ``[B*T, C*k] @ [C*k, O]``.

    On CPU, oneDNN's convolution (forward + backward) is slow on the published U-Net's wide levels: at batch 256,
    a 1024 -> 1024 kernel-5 layer at T = 4 took 1.6x as long as this product in fp32 and 6.3x under bf16 autocast,
    whose bf16 convolution gained nothing over fp32 there (``bench/conv1d.py`` prints the table per layer).
    Layers under :data:`GEMM_MIN_CHANNELS` inputs, and inference, keep the native convolution, which is as fast or
    faster there. The result equals ``nn.Conv1d``'s up to float rounding (tests/test_models.py).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 3 or self.in_channels < GEMM_MIN_CHANNELS or not torch.is_grad_enabled():
            return super().forward(x)
        return self.gemm_forward(x)

    def gemm_forward(self, x: torch.Tensor) -> torch.Tensor:
        """The im2col product at any length: ``x [B, C, T]`` -> ``[B, O, T]``."""
        batch, channels, length = x.shape
        k, pad = self.kernel_size[0], self.padding[0]
        cols = F.pad(x, (pad, pad)).unfold(2, k, 1).permute(0, 2, 1, 3).reshape(batch * length, channels * k)
        weight = self.weight.reshape(self.out_channels, channels * k)
        out = cols @ weight.t() if self.bias is None else torch.addmm(self.bias, cols, weight.t())
        return out.reshape(batch, length, self.out_channels).transpose(1, 2)


def conv_block(in_ch: int, out_ch: int, kernel_size: int, n_groups: int) -> nn.Sequential:
    """``Conv1d (same length) -> GroupNorm -> Mish`` over ``[B, C, T]``."""
    return nn.Sequential(
        GemmConv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2),
        nn.GroupNorm(n_groups, out_ch),
        nn.Mish(),
    )


class FiLMResBlock(nn.Module):
    """Two conv blocks; the first one's output is scaled and shifted by ``Linear(Mish(cond))``; residual."""

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel_size: int, n_groups: int) -> None:
        super().__init__()
        self.conv1 = conv_block(in_ch, out_ch, kernel_size, n_groups)
        self.conv2 = conv_block(out_ch, out_ch, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_ch))
        self.skip = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``x [B, in_ch, T]``, ``cond [B, cond_dim]`` -> ``[B, out_ch, T]``."""
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.conv2(scale * self.conv1(x) + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Noise-prediction U-Net: ``(x_t [B, T, A], t [B], global_cond [B, G]) -> [B, T, A]``.

    Args:
        input_dim: action size ``A`` (channels).
        global_cond_dim: ``G`` (Diffusion Policy low-dim: ``obs_dim * n_obs_steps``).
        step_embed_dim: width of the diffusion-step embedding (published: 256).
        down_dims: channels per level (published: (256, 512, 1024)).
        kernel_size: odd temporal kernel (published: 5).
        n_groups: GroupNorm groups (published: 8); every entry of ``down_dims`` must be divisible by it.
    """

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int,
        step_embed_dim: int = 256,
        down_dims: Sequence[int] = (256, 512, 1024),
        kernel_size: int = 5,
        n_groups: int = 8,
    ) -> None:
        super().__init__()
        self.step_encoder = nn.Sequential(
            SinusoidalEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )
        cond_dim = step_embed_dim + global_cond_dim

        def block(i: int, o: int) -> FiLMResBlock:
            return FiLMResBlock(i, o, cond_dim, kernel_size, n_groups)

        dims = [input_dim, *down_dims]
        levels = list(zip(dims[:-1], dims[1:], strict=True))
        self.down = nn.ModuleList()
        for index, (i, o) in enumerate(levels):
            last = index == len(levels) - 1
            resample = nn.Identity() if last else nn.Conv1d(o, o, 3, stride=2, padding=1)
            self.down.append(nn.ModuleList([block(i, o), block(o, o), resample]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        # Going up, each level concatenates the skip of the matching down level (same width) on channels.
        # The highest-resolution skip is not used, as in the published network.
        self.up = nn.ModuleList()
        for i, o in reversed(levels[1:]):
            upsample = nn.ConvTranspose1d(i, i, 4, stride=2, padding=1)
            self.up.append(nn.ModuleList([block(2 * o, i), block(i, i), upsample]))
        self.final = nn.Sequential(
            conv_block(down_dims[0], down_dims[0], kernel_size, n_groups),
            nn.Conv1d(down_dims[0], input_dim, 1),
        )

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int, global_cond: torch.Tensor) -> torch.Tensor:
        """``sample [B, T, A]``, ``timestep`` scalar or ``[B]``, ``global_cond [B, G]`` -> ``[B, T, A]``."""
        batch = sample.shape[0]
        t = torch.as_tensor(timestep, device=sample.device).reshape(-1).expand(batch)
        cond = torch.cat([self.step_encoder(t), global_cond], dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(res2(res1(x, cond), cond))
        return self.final(x).transpose(1, 2)
