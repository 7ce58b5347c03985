"""Adaptation methods: how a source segment becomes targets in the new scene, chosen by `adapt=` from the one
registry in `mgtorch/adapt/registry.py`.

An adapter turns a source segment (its controller target poses and the reference object's pose at the segment
start) into a `SegmentPlan`; the generator asks the plan for the k-th target pose at every control tick and
passes the environment, so methods that re-target online (DMPs follow a moving object) can read the scene.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mgtorch.datagen.config import AdaptConfig
    from mgtorch.envs.base import ManipulationEnv


class SegmentPlan(ABC):
    """Target poses for one subtask, produced tick by tick."""

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def target(self, k: int, env: ManipulationEnv) -> np.ndarray:
        """T_world_target [4, 4] for tick k of the segment; the generator asks for k = 0, 1, ... in order, once
        each, and tick 0 is `first_target()` (the transit ends there)."""

    def first_target(self) -> np.ndarray:
        """T_world_target [4, 4] of tick 0, known before execution starts: the transit interpolates to it and
        tick 0 then executes it."""
        raise NotImplementedError


class ArrayPlan(SegmentPlan):
    """A plan computed entirely in advance: [T, 4, 4] target poses."""

    def __init__(self, targets: np.ndarray) -> None:
        self.targets = targets

    def __len__(self) -> int:
        return len(self.targets)

    def target(self, k: int, env: ManipulationEnv) -> np.ndarray:
        return self.targets[k]

    def first_target(self) -> np.ndarray:
        return self.targets[0]


class Adapter(ABC):
    """Builds a plan from a source segment.

    src_targets: [T, 4, 4] source controller targets T_world_target; T_obj_src / T_obj_now: [4, 4] reference
    object at the source segment's start and in the current scene (None for subtasks without an object).
    """

    @classmethod
    def from_config(cls, cfg: AdaptConfig) -> Adapter:
        """The adapter `adapt=` names, built with the fields of `cfg` it uses (none by default)."""
        return cls()

    @abstractmethod
    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None, frame_offset: np.ndarray | None = None) -> SegmentPlan:
        """frame_offset [4, 4]: the object frame used, in the object body's frame (a symmetric object's chosen
        equivalent: T_obj_now is the body pose times it). Methods that re-read the object online apply it."""
