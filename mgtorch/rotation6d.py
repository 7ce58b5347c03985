"""The continuous 6-D rotation representation (Zhou et al., "On the Continuity of Rotation Representations in
Neural Networks", 2019): what a network outputs for an absolute orientation (mgtorch/training/actions.py), apart
from the frame and pose algebra of mgtorch.geometry. Batched torch functions, differentiable."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["matrix_to_rot6d", "rot6d_to_matrix"]


def matrix_to_rot6d(R: Tensor) -> Tensor:
    """The continuous 6-D rotation representation (Zhou et al., 2019): ``[..., 6]``, the first two columns of
    ``R [..., 3, 3]`` (column 0, then column 1), as Diffusion Policy's absolute-pose actions use it."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rot6d_to_matrix(d6: Tensor) -> Tensor:
    """Rotations ``[..., 3, 3]`` from 6-D vectors ``[..., 6]`` by Gram-Schmidt: column 0 is the first half
    normalised, column 1 the second half made orthogonal to it and normalised, column 2 their cross product.
    Any pair of non-parallel vectors maps to a proper rotation (a network's output need not be orthonormal);
    ``rot6d_to_matrix(matrix_to_rot6d(R)) == R`` for rotations."""
    a, b = d6[..., :3], d6[..., 3:6]
    x = a / a.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(d6.dtype).tiny)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / b.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(d6.dtype).tiny)
    return torch.stack([x, y, torch.linalg.cross(x, y)], dim=-1)
