"""What a task declares: its scene, objects, reset distributions, subtasks, signals and success predicate.

Adding a task means writing one module in `mgtorch/envs/tasks/` (a `Task` subclass with its `name`, plus its MJCF
beside it) and listing the class in `mgtorch/envs/registry.py`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mgtorch.envs.base import ManipulationEnv


@dataclass(frozen=True)
class SubtaskSpec:
    """One object-centric subtask of a task (MimicGen's `subtask_term_signal` / `object_ref` pair).

    object_ref: the object the end-effector motion is expressed against (None: replay untransformed).
    term_signal: name of the binary signal whose first 0->1 transition ends the subtask (None for the last).
    term_offset_range: random shift (steps) applied to the boundary at each generation attempt.
    holds: the object that must stay grasped while the gripper is closed during this subtask (the subtask
        constraint DMP generation aborts on, e.g. the cube slipped out of the fingers); None: no constraint.
    """

    name: str
    object_ref: str | None
    term_signal: str | None
    term_offset_range: tuple[int, int] = (0, 0)
    holds: str | None = None


# the low-dim observation keys a policy reads by default (robomimic's low-dim set; each task may declare its own)
LOW_DIM_OBS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")
PROPRIO_KEYS = LOW_DIM_OBS_KEYS[:3]  # the arm's own state: what an image policy reads beside its cameras


@dataclass(frozen=True)
class Placement:
    """One object's reset distribution as the task declares it: x and y uniform in these ranges (m, world frame,
    about the table centre), yaw uniform in `yaw` (rad, about world z; None: uniform in [0, 2 pi)). A range
    (v, v) is a fixed value. Rejection against other objects (robosuite's `ensure_valid_placement`) may thin the
    draws near other objects but never moves one outside its ranges."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] | None = None


class Task(ABC):
    """Base class of every task. Subclasses set the class attributes and implement the abstract methods."""

    name: str = ""  # the registry's key (mgtorch/envs/registry.py)
    # the task in one sentence, as a dataset's task text carries it (a LeRobotDataset's `task`; "": the name)
    instruction: str = ""
    xml_file: Path
    objects: tuple[str, ...] = ()  # names of the bodies whose poses datagen_info records
    variants: tuple[str, ...] = ("D0",)
    subtasks: tuple[SubtaskSpec, ...] = ()
    horizon: int = 400  # control steps per episode for rollouts
    obs_keys: tuple[str, ...] = LOW_DIM_OBS_KEYS  # what a low-dim policy reads by default, in this order
    proprio_keys: tuple[str, ...] = PROPRIO_KEYS  # what an image policy reads beside its cameras by default
    table_z: float = 0.8  # height of the table top (m): robosuite's 0.80, or 0.82 in its pegs arena
    perturb_object: str = ""  # the object `perturb=dynamic` moves (the first subtask's reference object)
    # object -> n: the object looks (and is grasped) the same after turning by 2 pi / n about its own z axis
    # (a cube: 4). Generation then uses, of those n equivalent frames, the one closest to the source's.
    symmetries: dict[str, int] = {}  # noqa: RUF012  (read-only class data)
    # variant -> MimicGen's published data generation rate (%), for reports to set beside ours (none: {})
    mimicgen_rates: dict[str, float] = {}  # noqa: RUF012  (read-only class data)

    @abstractmethod
    def sample_scene(self, env: ManipulationEnv, rng: np.random.Generator, variant: str) -> None:
        """Place the task's objects by sampling the variant's reset distribution (writes env.data.qpos)."""

    @abstractmethod
    def placements(self, variant: str) -> dict[str, Placement]:
        """The reset distribution `sample_scene` draws from, per object it places (body name -> Placement)."""

    @abstractmethod
    def subtask_signals(self, env: ManipulationEnv) -> dict[str, bool]:
        """Current value of every subtask termination signal."""

    @abstractmethod
    def is_success(self, env: ManipulationEnv) -> bool:
        """The task's success predicate on the current simulator state."""

    @abstractmethod
    def object_obs(self, env: ManipulationEnv) -> np.ndarray:
        """robomimic's flat `object` observation (object poses and relative positions)."""
