"""The trajectory cost and optimiser of `datagen.transit=optimize` as first written, kept as the reference that
mgtorch/datagen/trajopt.py is checked against (tests/test_trajopt.py: the same costs on fixed inputs) and timed
against (bench/transit.py: seconds per optimisation, before and after).

The reference differentiates pytorch-kinematics' FK (`PandaKinematics.fk_frames`) and every op after it by
autograd, and steps with torch.optim.Adam; trajopt.py computes the same cost through `ChainPoints` (one FK node
with its own backward) and `clearance` (the penalty and its gradient in one pass), with Adam written out.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from mgtorch.datagen.clearance import box_sdf
from mgtorch.datagen.trajopt import ARM_FRAMES, ARM_RADIUS, DT, HAND_POINTS, HAND_RADIUS
from mgtorch.envs.controller import JOINT_SPEED_LIMITS
from mgtorch.kinematics import PandaKinematics


class ReferenceCost(nn.Module):
    """`TransitCost` as first written: cost(Q [B, N, 7]) -> [B] through `kin.fk_frames` (kin built with
    analytical_grad=False) and autograd of every op."""

    def __init__(self, kin: PandaKinematics, q0: Tensor, T_goal: Tensor, boxes: tuple[Tensor, Tensor],
                 held_points: Tensor, margin: float = 0.03) -> None:
        """boxes: (T_world_box [G, 4, 4], half [G, 3]); held_points [H, 3] in the grip-site frame (H may be 0)."""
        super().__init__()
        self.kin, self.q0, self.T_goal, self.boxes, self.held, self.margin = kin, q0, T_goal, boxes, held_points, margin
        self.v_max = 0.6 * torch.tensor(JOINT_SPEED_LIMITS, dtype=q0.dtype)
        self.hand_points = torch.tensor(HAND_POINTS, dtype=q0.dtype)
        self.terms: dict[str, Tensor] = {}

    def forward(self, Q: Tensor) -> Tensor:
        kin, B = self.kin, Q.shape[0]
        full = torch.cat((self.q0.expand(B, 1, 7), Q), dim=1)  # [B, N + 1, 7]
        frames = kin.fk_frames(Q, (*ARM_FRAMES, "grip_site"))
        T_eef = frames["grip_site"]  # [B, N, 4, 4]
        goal = ((T_eef[:, -1, :3, 3] - self.T_goal[:3, 3]) ** 2).sum(-1) / 0.005**2 \
            + ((T_eef[:, -1, :3, :3] - self.T_goal[:3, :3]) ** 2).sum((-1, -2)) / 0.05**2
        acc = full[:, 2:] - 2 * full[:, 1:-1] + full[:, :-2]
        smooth = (acc**2).sum((-1, -2)) / 0.01**2
        lo, hi = kin.q_min + 0.05, kin.q_max - 0.05
        limits = ((Q - hi).clamp_min(0) ** 2 + (lo - Q).clamp_min(0) ** 2).sum((-1, -2)) / 0.01**2
        speed = (((full[:, 1:] - full[:, :-1]).abs() / DT - self.v_max).clamp_min(0) ** 2).sum((-1, -2)) / 0.1**2
        centres = torch.stack([frames[f][..., :3, 3] for f in ARM_FRAMES], dim=-2)  # [B, N, F, 3]
        mids = 0.5 * (centres[..., 1:, :] + centres[..., :-1, :])
        T_hand = frames["hand"]
        hand = (T_hand[..., None, :3, :3] @ self.hand_points[:, :, None])[..., 0] + T_hand[..., None, :3, 3]
        pts = torch.cat((centres, mids, hand), dim=-2)
        radii = torch.full(pts.shape[-2:-1], ARM_RADIUS, dtype=Q.dtype)
        radii[-len(HAND_POINTS):] = HAND_RADIUS
        if len(self.held):
            held = (T_eef[..., None, :3, :3] @ self.held[:, :, None])[..., 0] + T_eef[..., None, :3, 3]
            pts = torch.cat((pts, held), dim=-2)
            radii = torch.cat((radii, torch.full((len(self.held),), 0.01, dtype=Q.dtype)))
        clearance = torch.zeros(B, dtype=Q.dtype)
        if len(self.boxes[0]):
            sdf = box_sdf(pts, *self.boxes)  # [B, N, P, G]
            pen = (radii[:, None] + self.margin - sdf).clamp_min(0) / self.margin
            # the last two waypoints are at the goal, which may lie close to the object it is about
            clearance = (pen[:, :-2] ** 2).sum((-1, -2, -3))
        self.terms = {"goal": goal, "smooth": smooth, "limits": limits, "speed": speed, "clearance": clearance}
        return goal + smooth + limits + speed + 100.0 * clearance


def reference_optimize(cost: nn.Module, Q_init: Tensor, iters: int = 100,
                       lr: float = 0.02) -> tuple[Tensor, Tensor]:
    """`trajopt.optimize` by torch.optim.Adam and ExponentialLR: (Q [B, N, 7], cost [B]) at the end."""
    Q = Q_init.clone().requires_grad_(True)
    opt = torch.optim.Adam([Q], lr=lr)
    decay = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.1 ** (1 / iters))  # to a tenth at the end
    for _ in range(iters):
        opt.zero_grad(set_to_none=True)
        c = cost(Q)
        c.sum().backward()
        opt.step()
        decay.step()
    with torch.no_grad():
        return Q.detach(), cost(Q)
