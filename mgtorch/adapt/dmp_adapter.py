"""DynaMimicGen adaptation: one pose DMP per subtask segment, goal re-derived from the object every tick.

    g(t) = T_obj(t) @ T_obj_src^-1 @ T_src[-1]      (the source end pose, kept relative to the object)

The DMP is fitted in closed form to the source segment's controller targets (positions and quaternions,
dt = one control step) and started from the robot's actual commanded pose when the segment begins, so the
motion bends towards the object wherever it has moved since the segment started.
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
    def __init__(self, dmp: PoseDMP, length: int, T_first: np.ndarray, T_goal_in_obj: np.ndarray | None,
                 T_goal_fixed: np.ndarray, object_name: str | None) -> None:
        self.dmp, self.length = dmp, length
        self.T_first, self.T_goal_in_obj, self.T_goal_fixed = T_first, T_goal_in_obj, T_goal_fixed
        self.object_name = object_name
        self.state = None

    def __len__(self) -> int:
        return self.length

    def first_target(self) -> np.ndarray:
        return self.T_first

    def goal(self, env: ManipulationEnv) -> np.ndarray:
        if self.T_goal_in_obj is None or self.object_name is None:
            return self.T_goal_fixed
        return env.object_pose(self.object_name) @ self.T_goal_in_obj

    def target(self, k: int, env: ManipulationEnv) -> np.ndarray:
        with torch.no_grad():
            if self.state is None:  # start from where the robot is actually commanded now
                T0 = torch.from_numpy(env.last_target)
                self.state = self.dmp.init_state(T0[None, :3, 3], matrix_to_quat(T0[:3, :3])[None])
            g = torch.from_numpy(self.goal(env))
            self.state = self.dmp.step(self.state, g[None, :3, 3], matrix_to_quat(g[:3, :3])[None], CONTROL_DT)
            return pose_from_pos_quat(self.state.position.y[0], self.state.orientation.y[0]).numpy()


@register_adapter("dmp")
class DMPAdapter(Adapter):
    def __init__(self, num_basis: int = 100) -> None:
        self.config = DMPConfig(num_basis=num_basis)

    def plan(self, src_targets: np.ndarray, T_obj_src: np.ndarray | None, T_obj_now: np.ndarray | None,
             object_name: str | None) -> SegmentPlan:
        if len(src_targets) < 4:
            return ArrayPlan(src_targets)
        dmp = PoseDMP(1, self.config).double()
        pos = torch.from_numpy(src_targets[:, :3, 3])[None]
        dmp.fit(pos, _continuous_quats(src_targets[:, :3, :3])[None], CONTROL_DT)
        if T_obj_src is None or T_obj_now is None:
            return DMPPlan(dmp, len(src_targets), src_targets[0], None, src_targets[-1], None)
        T_rel = np.linalg.inv(T_obj_src)
        first = T_obj_now @ T_rel @ src_targets[0]
        return DMPPlan(dmp, len(src_targets), first, T_rel @ src_targets[-1], src_targets[-1], object_name)
