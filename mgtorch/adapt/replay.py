"""Replay: the source segment's targets untransformed (the baseline an adaptation ablation needs)."""

from __future__ import annotations

import numpy as np

from mgtorch.adapt.base import Adapter, ArrayPlan, SegmentPlan


class ReplayAdapter(Adapter):
    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None, frame_offset: np.ndarray | None = None) -> SegmentPlan:
        return ArrayPlan(src_targets)
