"""World positions of points fixed on the Panda's links, with an exact hand-written backward: the FK of
trajectory optimisation (mgtorch/datagen/trajopt.py).

`PandaKinematics.fk_frames` runs pytorch-kinematics' FK, whose autograd graph over a [B, 7] batch is a few hundred
small ops (its analytical backward is exact for the grip site only), and the poses it returns are then sliced into
the few points a cost reads, each slice another node. `ChainPoints` takes the points up front (a frame of the chain
and a position in it, each) and computes their world positions from the same chain (the offsets and joint axes
`PandaKinematics` rewrote in float64 from the MJCF) in a couple of dozen batched ops. Its backward is the geometric
Jacobian: a revolute joint j with world axis z_j through o_j (the origin of its body, where the Panda's joints sit)
moves every point x fixed to a frame at or after it along z_j x (x - o_j), so with G_x the gradient of a loss L with
respect to x,

    dL/dq_j = z_j . sum_{x after j} (x - o_j) x G_x = z_j . (sum_x x x G_x - o_j x sum_x G_x),

both sums one product with the [7, P] matrix of which points come after which joint. First order only (no double
backward). A frame's orientation enters a cost through points too: |R - R*|_F^2 is the sum over the axes e_c of
|(x_c - x_0) - R* e_c|^2 with x_0 the frame's origin and x_c at e_c in it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from mgtorch.kinematics import KinematicsError, PandaKinematics


class _PointsFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q: Tensor, mod: ChainPoints) -> Tensor:  # type: ignore[override]
        """q [M, 7] -> world positions [M, P, 3] of mod's points."""
        M = q.shape[0]
        s, c = torch.sin(q), torch.cos(q)
        # each joint's body offset then its rotation (Rodrigues: I + sin K + (1 - cos) K^2, K its axis' skew)
        local = mod.offset_R[mod.joint_frame] @ (mod.eye3 + s[..., None, None] * mod.K
                                                 + (1 - c)[..., None, None] * mod.K2)  # [M, 7, 3, 3]
        R = mod.T_world_base[:3, :3].expand(M, 3, 3)
        p = mod.T_world_base[:3, 3].expand(M, 3)
        Rs, ps = [], []
        for f, j in enumerate(mod.joint_of):
            p = p + R @ mod.offset_p[f]
            R = R @ (local[:, j] if j >= 0 else mod.offset_R[f])
            Rs.append(R)
            ps.append(p)
        R_all, p_all = torch.stack(Rs, 1), torch.stack(ps, 1)  # [M, F, 3, 3], [M, F, 3]
        # points in runs of one frame: a product per run (cheaper than gathering a rotation per point)
        x = torch.cat([(R_all[:, f] @ mod.local[a:b].T).transpose(-1, -2) + p_all[:, f, None] for f, a, b in mod.runs],
                      dim=1)
        jf = mod.joint_frame
        z = (R_all[:, jf] @ mod.axis[:, :, None])[..., 0]  # [M, 7, 3] world axes (a rotation keeps its axis)
        ctx.save_for_backward(x, z, p_all[:, jf])
        ctx.after = mod.after
        return x

    @staticmethod
    def backward(ctx, G: Tensor) -> tuple[Tensor, None]:  # type: ignore[override]
        x, z, o = ctx.saved_tensors
        S = ctx.after @ torch.cat((torch.linalg.cross(x, G), G), -1)  # [M, 7, 6]: sums over the points after each joint
        return (z * (S[..., :3] - torch.linalg.cross(o, S[..., 3:]))).sum(-1), None


class ChainPoints(nn.Module):
    """forward(q [..., 7]) -> [..., P, 3]: world positions of P points, point i fixed at `local[i]` (m) in frame
    `frames[i]` of `kin` (a body ``link1 .. link7``, ``hand``, or ``grip_site``), in kin's dtype; equal to
    `kin.fk_frames(q)[frames[i]] @ local[i]`."""

    def __init__(self, kin: PandaKinematics, frames: Sequence[str], local: Tensor) -> None:
        super().__init__()
        dt = kin.T_world_base.dtype
        names: tuple[str, ...] = kin.frame_names[1:]  # link0 is T_world_base itself
        unknown = [f for f in frames if f not in names]
        if unknown or len(frames) != len(local):
            raise KinematicsError(f"ChainPoints needs one frame of {list(names)} per point; got {list(frames)} for "
                             f"{len(local)} points")
        offsets, joint_of, axes, joint_frame = [], [], [], []
        joints = list(kin.chain.get_joint_parameter_names())
        for f, name in enumerate(names):
            frame = kin.chain.find_frame(name)
            offsets.append(frame.link.offset.get_matrix()[0].to(dt))
            if frame.joint.joint_type == "revolute":
                joint_of.append(joints.index(frame.joint.name))
                axes.append(frame.joint.axis.to(dt) / frame.joint.axis.norm())
                joint_frame.append(f)
            else:
                joint_of.append(-1)
        if [joint_of[f] for f in joint_frame] != list(range(len(joints))):
            raise KinematicsError(f"ChainPoints expects the chain's joints in order along its frames; got {joint_of}")
        O = torch.stack(offsets)
        self.joint_of = tuple(joint_of)
        self.joint_frame = torch.tensor(joint_frame)
        self.point_frame = torch.tensor([names.index(f) for f in frames], dtype=torch.long)
        starts = [i for i in range(len(frames)) if i == 0 or frames[i] != frames[i - 1]]
        self.runs = [(names.index(frames[a]), a, b) for a, b in zip(starts, [*starts[1:], len(frames)], strict=True)]
        for name, value in (("T_world_base", kin.T_world_base.clone()), ("offset_R", O[:, :3, :3].contiguous()),
                            ("offset_p", O[:, :3, 3].contiguous()), ("axis", torch.stack(axes)),
                            ("local", torch.as_tensor(local, dtype=dt).reshape(-1, 3)),
                            ("eye3", torch.eye(3, dtype=dt)),
                            # after[j, i]: point i moves with joint j (its frame is joint j's or a later one)
                            ("after", (self.point_frame[None, :] >= self.joint_frame[:, None]).to(dt))):
            self.register_buffer(name, value, persistent=False)
        a = self.axis
        zero = torch.zeros_like(a[:, 0])
        K = torch.stack((torch.stack((zero, -a[:, 2], a[:, 1]), -1), torch.stack((a[:, 2], zero, -a[:, 0]), -1),
                         torch.stack((-a[:, 1], a[:, 0], zero), -1)), -2)  # [7, 3, 3]: K b = a x b
        self.register_buffer("K", K, persistent=False)
        self.register_buffer("K2", K @ K, persistent=False)

    def forward(self, q: Tensor) -> Tensor:
        if q.shape[-1] != 7 or q.dtype != self.local.dtype:
            raise KinematicsError(f"q must be [..., 7] {self.local.dtype}; got {tuple(q.shape)} {q.dtype}")
        x = _PointsFn.apply(q.reshape(-1, 7), self)
        return x.reshape(*q.shape[:-1], len(self.local), 3)
