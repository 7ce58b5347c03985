"""DynaMimicGen adaptation: one pose DMP per subtask segment, goal re-derived from the object every tick.

    g(t) = T_obj(t) @ T_obj_src^-1 @ T_src[-1]      (the source end pose, kept relative to the object)

The DMP is fitted in closed form to the source segment's controller targets (positions and quaternions,
dt = one control step) and started from the robot's actual commanded pose when the segment begins, so the
motion bends towards the object wherever it has moved since the segment started.

Frame: for a segment with a reference object the DMP runs in that object's frame (the source targets are
expressed as T_obj_src^-1 @ T_src, the start as T_obj(t0)^-1 @ T_robot, and each tick's output is mapped back
with T_obj(t)). The goal above is then the constant T_obj_src^-1 @ T_src[-1] in that frame and the world target
follows the object as it moves. The frame matters because the forcing term is scaled per dimension by
(g - y0) / (g_demo - y0_demo): in world coordinates a new scene that turns the displacement (the object turned)
divides by a demonstrated component that may be a millimetre and blows the shape up; in the object frame the
displacement is the demonstrated one whenever the robot starts where the source started relative to the object,
so the shape is reproduced, and it only scales where the start really differs. Segments without an object run
in the world frame.
"""

from __future__ import annotations

import numpy as np
import torch

from mgtorch.adapt.base import Adapter, ArrayPlan, SegmentPlan, register_adapter
from mgtorch.adapt.dmp import DMPConfig, PoseDMP
from mgtorch.envs.base import ManipulationEnv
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
    """Runs the DMP tick by tick in the frame of `object_name` (world frame when None)."""

    def __init__(self, dmp: PoseDMP, length: int, T_first: np.ndarray, T_goal: np.ndarray,
                 object_name: str | None, frame_offset: np.ndarray | None = None) -> None:
        self.dmp, self.length = dmp, length
        self.frame_offset = np.eye(4) if frame_offset is None else frame_offset
        self.T_first, self.T_goal = T_first, T_goal  # T_goal in the DMP's frame
        self.object_name = object_name
        self.state = None
        g = torch.from_numpy(T_goal)
        self._goal_pos, self._goal_quat = g[None, :3, 3], matrix_to_quat(g[:3, :3])[None]

    def __len__(self) -> int:
        return self.length

    def first_target(self) -> np.ndarray:
        return self.T_first

    def frame(self, env: ManipulationEnv) -> np.ndarray:
        """T_world_frame now: the reference object's pose (its chosen symmetric frame), or the identity."""
        return np.eye(4) if self.object_name is None else env.object_pose(self.object_name) @ self.frame_offset

    def goal(self, env: ManipulationEnv) -> np.ndarray:
        """The goal in the world now: T_obj(t) @ T_obj_src^-1 @ T_src[-1]."""
        return self.frame(env) @ self.T_goal

    def target(self, k: int, env: ManipulationEnv) -> np.ndarray:
        T_frame = self.frame(env)
        with torch.no_grad():
            if self.state is None:  # start from where the robot is actually commanded now: tick 0 is y(0)
                T0 = torch.from_numpy(np.linalg.solve(T_frame, env.last_target))
                self.state = self.dmp.init_state(T0[None, :3, 3], matrix_to_quat(T0[:3, :3])[None])
                # the goal is fixed in the DMP's frame: its forcing scales are too
                self._scales = (self.dmp.position.goal_scale(self._goal_pos, self.state.position.y0),
                                self.dmp.orientation.goal_scale(self._goal_quat, self.state.orientation.y0))
            else:  # tick k is y(k dt), as the source's k-th target is k control steps after its first
                self.state = self.dmp.step(self.state, self._goal_pos, self._goal_quat, CONTROL_DT,
                                           scales=self._scales)
            y = pose_from_pos_quat(self.state.position.y[0], self.state.orientation.y[0]).numpy()
        return T_frame @ y


@register_adapter("dmp")
class DMPAdapter(Adapter):
    def __init__(self, num_basis: int = 100) -> None:
        self.config = DMPConfig(num_basis=num_basis)

    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None, frame_offset: np.ndarray | None = None) -> SegmentPlan:
        if len(src_targets) < 4:
            return ArrayPlan(src_targets)
        use_object = T_obj_src is not None and T_obj_now is not None and object_name is not None
        local = np.linalg.inv(T_obj_src) @ src_targets if use_object else src_targets
        dmp = PoseDMP(1, self.config).double()
        dmp.fit(torch.from_numpy(local[:, :3, 3])[None], _continuous_quats(local[:, :3, :3])[None], CONTROL_DT)
        first = T_obj_now @ local[0] if use_object else src_targets[0]
        return DMPPlan(dmp, len(src_targets), first, local[-1], object_name if use_object else None,
                       np.eye(4) if frame_offset is None else frame_offset)
