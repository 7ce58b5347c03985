"""DynaMimicGen adaptation: one pose DMP per subtask segment, goal re-derived from the object every tick.

    g(t) = T_obj(t) @ T_obj_src^-1 @ T_src[-1]      (the source end pose, kept relative to the object)

The DMP is fitted in closed form to the source segment's controller targets (positions and quaternions,
dt = one control step) and started at rest on the segment's first pose T_first = T_obj(t0) @ T_obj_src^-1 @
T_src[0], where the generator's transit ends: tick 0 is that pose, sent once. It starts from that planned pose,
not from the noisy target the controller was last given, as the generator chains its planned waypoints.

Two frames to integrate in (`adapt.frame`):

- ``object`` (default): the DMP runs in the reference object's frame (the source targets are expressed as
  T_obj_src^-1 @ T_src, the start as T_obj(t0)^-1 @ T_first, and each tick's output is mapped back with T_obj(t)).
  The goal above is then the constant T_obj_src^-1 @ T_src[-1] in that frame, and the world target follows the
  object as it moves: a moving object re-anchors the whole motion every tick. The frame matters because the
  forcing term is scaled per dimension by (g - y0) / (g_demo - y0_demo): in world coordinates a new scene that
  turns the displacement (the object turned) divides by a demonstrated component that may be a millimetre and
  blows the shape up; in the object frame the displacement is the demonstrated one whenever the robot starts
  where the source started relative to the object, so the shape is reproduced, and it only scales where the
  start really differs.
- ``world``: DynaMimicGen's form. The DMP is fitted to the source targets in world coordinates, starts from the
  world pose and integrates towards the world goal g(t) recomputed every tick (with it the forcing's goal scale
  g(t) - y0), so a goal that moves bends the spring-damper's motion smoothly instead of moving it rigidly; the
  per-axis scaling above applies as the paper has it.

Segments without a reference object run in the world frame either way (the goal is the source's end pose).
Measured against each other, and how both differ from DynaMimicGen: docs/differences.md.
"""

from __future__ import annotations

import numpy as np
import torch

from mgtorch.adapt.base import Adapter, ArrayPlan, SegmentPlan
from mgtorch.adapt.dmp import DMPConfig, PoseDMP, PoseDMPState
from mgtorch.datagen.config import DMP_FRAMES, AdaptConfig
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError
from mgtorch.geometry import matrix_to_quat, pose_from_pos_quat

CONTROL_DT = 0.05


def _continuous_quats(R: np.ndarray) -> torch.Tensor:
    """[T, 3, 3] -> [T, 4] (x, y, z, w) quaternions with consecutive signs agreeing."""
    q = matrix_to_quat(torch.from_numpy(R))
    sign = torch.sign((q[1:] * q[:-1]).sum(-1))
    sign[sign == 0] = 1
    flips = torch.cat([torch.ones(1, dtype=q.dtype), torch.cumprod(sign, 0)])
    return q * flips[:, None]


class DMPPlan(SegmentPlan):
    """Runs the DMP tick by tick in the frame of `object_name` (`integrate_in="object"`) or in the world frame
    towards the object's goal (`"world"`); world frame throughout when `object_name` is None.

    dmp: fitted to the source segment in the frame it integrates in. T_first [4, 4]: tick 0, T_world_target.
    T_goal [4, 4]: the source's end pose in the reference object's frame (in the world without an object).
    """

    def __init__(self, dmp: PoseDMP, length: int, T_first: np.ndarray, T_goal: np.ndarray,
                 object_name: str | None, frame_offset: np.ndarray | None = None,
                 integrate_in: str = "object") -> None:
        _check_frame(integrate_in)
        self.dmp, self.length = dmp, length
        self.frame_offset = np.eye(4) if frame_offset is None else frame_offset
        self.T_first, self.T_goal = T_first, T_goal
        self.object_name = object_name
        self.integrate_in = integrate_in
        self.state: PoseDMPState | None = None
        self.tick = -1
        self._scales: tuple[torch.Tensor, torch.Tensor] | None = None

    def __len__(self) -> int:
        return self.length

    def first_target(self) -> np.ndarray:
        return self.T_first

    def frame(self, env: ManipulationEnv) -> np.ndarray:
        """T_world_obj now: the reference object's pose (its chosen symmetric frame), or the identity."""
        return np.eye(4) if self.object_name is None else env.object_pose(self.object_name) @ self.frame_offset

    def goal(self, env: ManipulationEnv) -> np.ndarray:
        """The goal in the world now: T_obj(t) @ T_obj_src^-1 @ T_src[-1]."""
        return self.frame(env) @ self.T_goal

    def target(self, k: int, env: ManipulationEnv) -> np.ndarray:
        if k < self.tick:
            raise ValueError(f"a DMP plan runs forward: tick {k} asked after tick {self.tick}")
        T_frame = self.frame(env)
        in_world = self.integrate_in == "world"
        # the goal in the DMP's frame: moving with the object in the world, constant in the object's frame
        goal = torch.from_numpy(T_frame @ self.T_goal if in_world else self.T_goal)
        goal_pos, goal_quat = goal[None, :3, 3], matrix_to_quat(goal[:3, :3])[None]
        with torch.no_grad():
            if self.state is None:  # tick 0 is y(0), at rest on the first pose (where the transit ends)
                T0 = torch.from_numpy(self.T_first if in_world else np.linalg.solve(T_frame, self.T_first))
                self.state = self.dmp.init_state(T0[None, :3, 3], matrix_to_quat(T0[:3, :3])[None])
                self.tick = 0
                if not in_world:  # the goal is fixed in the object's frame: its forcing scales are too
                    self._scales = (self.dmp.position.goal_scale(goal_pos, self.state.position.y0),
                                    self.dmp.orientation.goal_scale(goal_quat, self.state.orientation.y0))
            while self.tick < k:  # tick k is y(k dt), as the source's k-th target is k control steps after its first
                self.state = self.dmp.step(self.state, goal_pos, goal_quat, CONTROL_DT, scales=self._scales)
                self.tick += 1
            y = pose_from_pos_quat(self.state.position.y[0], self.state.orientation.y[0]).numpy()
        return y if in_world else T_frame @ y


def _check_frame(frame: str) -> None:
    if frame not in DMP_FRAMES:
        raise ConfigError(f"adapt.frame={frame!r} is not one of {list(DMP_FRAMES)}")


class DMPAdapter(Adapter):
    """frame: "object" or "world", the frame the DMP integrates in (module docstring)."""

    def __init__(self, num_basis: int = 100, frame: str = "object") -> None:
        _check_frame(frame)
        self.config = DMPConfig(num_basis=num_basis)
        self.frame = frame

    @classmethod
    def from_config(cls, cfg: AdaptConfig) -> DMPAdapter:
        return cls(frame=cfg.frame)

    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None, frame_offset: np.ndarray | None = None) -> SegmentPlan:
        if len(src_targets) < 4:
            return ArrayPlan(src_targets)
        use_object = T_obj_src is not None and T_obj_now is not None and object_name is not None
        local = np.linalg.inv(T_obj_src) @ src_targets if use_object else src_targets
        fitted = local if self.frame == "object" else src_targets
        dmp = PoseDMP(1, self.config).double()
        dmp.fit(torch.from_numpy(fitted[:, :3, 3])[None], _continuous_quats(fitted[:, :3, :3])[None], CONTROL_DT)
        first = T_obj_now @ local[0] if use_object else src_targets[0]
        return DMPPlan(dmp, len(src_targets), first, local[-1], object_name if use_object else None,
                       np.eye(4) if frame_offset is None else frame_offset, self.frame)
