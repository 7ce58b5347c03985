"""MimicGen's segment transform: keep the end-effector pose relative to the reference object.

    T_new[t] = T_obj_now @ T_obj_src^-1 @ T_src[t]

`SegmentTransform` is a batched, differentiable torch module (B segments of T poses at once); the adapter
wraps it for the generator.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from mgtorch.adapt.base import Adapter, ArrayPlan, SegmentPlan
from mgtorch.geometry import pose_compose, pose_inverse


class SegmentTransform(nn.Module):
    """forward(T_src [B, T, 4, 4], T_obj_src [B, 4, 4], T_obj_now [B, 4, 4]) -> T_new [B, T, 4, 4]."""

    def forward(self, T_src: Tensor, T_obj_src: Tensor, T_obj_now: Tensor) -> Tensor:
        T_delta = pose_compose(T_obj_now, pose_inverse(T_obj_src))  # [B, 4, 4]
        return T_delta.unsqueeze(-3) @ T_src


class TransformAdapter(Adapter):
    def __init__(self) -> None:
        self.module = SegmentTransform()

    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None, frame_offset: np.ndarray | None = None) -> SegmentPlan:
        if T_obj_src is None or T_obj_now is None:  # no reference object: replay untransformed
            return ArrayPlan(src_targets)
        with torch.inference_mode():  # the same kernels as no_grad, with less bookkeeping per op
            out = self.module(torch.from_numpy(src_targets)[None], torch.from_numpy(T_obj_src)[None],
                              torch.from_numpy(T_obj_now)[None])
        return ArrayPlan(out[0].numpy())
