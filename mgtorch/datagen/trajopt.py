"""`datagen.transit=optimize`: joint-space trajectory optimisation with torch autograd through the kinematics.

Variables: the waypoints Q [B, N, 7] after the fixed start q0 (B initialisations optimised at once, the best
kept). Cost per initialisation (`TransitCost`, all terms differentiable):

    goal        |p_N - p*|^2 / 5 mm^2 + |R_N - R*|_F^2 / 0.05^2        (grip site at the last waypoint)
    smooth      sum_k |q_{k+1} - 2 q_k + q_{k-1}|^2 / 0.01 rad^2      (finite-difference accelerations)
    limits      sum relu(q - q_max + 0.05)^2 + relu(q_min + 0.05 - q)^2, per 0.01 rad^2
    speed       sum relu(|q_{k+1} - q_k| / dt - 0.6 v_max)^2, per (0.1 rad/s)^2   (Franka's joint speed limits)
    clearance   100 sum relu(r + margin - sdf(c))^2 / margin^2 (margin 3 cm) over spheres c, r along the arm, the
                hand and on the held object against the scene's geometry, each geom by its oriented bounding box
                (MuJoCo's geom_aabb); the last two waypoints left out (the goal may be close to its object)

Warm start: the linear transit's poses (`transit_poses`) solved by batched IK, and the same poses lifted by
0.1 / 0.2 / 0.3 m or pushed sideways by +/- 0.15 m at mid-transit (a half sine), each solved by IK; with
`datagen.optimize_init=plan`, OMPL's collision-free path (mgtorch/datagen/planning.py) resampled to the N
waypoints comes first. The generator checks the results with MuJoCo (`ConfigChecker`), lowest final cost first,
and keeps the first that passes.

How it is computed: every point the cost reads (the grip site and its axes' tips, the arm frames' origins, the
hand's box, the held object's points) comes from one FK node with its own backward (`ChainPoints`,
mgtorch/chain_points.py), the clearance and its gradient from one pass over the sphere-box pairs near enough to
count (`clearance`, mgtorch/datagen/clearance.py), and Adam is written out; the cost is the one first written by
autograd through pytorch-kinematics (mgtorch/datagen/trajopt_reference.py), equal to it to rounding on fixed
inputs (tests/test_trajopt.py) at a third of the time (docs/transit.md).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from mgtorch.chain_points import ChainPoints
from mgtorch.datagen.clearance import box_sdf, clearance  # noqa: F401  (box_sdf: re-exported)
from mgtorch.envs.controller import JOINT_SPEED_LIMITS
from mgtorch.kinematics import PandaKinematics

ARM_FRAMES = ("link3", "link4", "link5", "link6", "link7", "hand")  # link0-2 stay near the base
ARM_RADIUS = 0.06  # m, spheres along the arm (the Panda's links are about 0.12 m across)
# along the hand's 0.19 m wide box (panda.xml hand_c: half sizes 0.025, 0.095, 0.022 at z 0.035), hand frame
HAND_POINTS = ((0.0, -0.07, 0.035), (0.0, 0.0, 0.035), (0.0, 0.07, 0.035))
HAND_RADIUS = 0.045
DT = 0.05  # s, one control step (20 Hz)
INITS = ((0.0, 0.0), (0.1, 0.0), (0.2, 0.0), (0.3, 0.0), (0.1, 0.15), (0.1, -0.15))  # (lift, sideways) m


class TransitCost(nn.Module):
    """cost(Q [B, N, 7]) -> [B]; q0 [7] is the fixed start, T_goal [4, 4] the pose to end on."""

    def __init__(self, kin: PandaKinematics, q0: Tensor, T_goal: Tensor, boxes: tuple[Tensor, Tensor],
                 held_points: Tensor, margin: float = 0.03) -> None:
        """boxes: (T_world_box [G, 4, 4], half [G, 3]); held_points [H, 3] in the grip-site frame (H may be 0)."""
        super().__init__()
        self.kin, self.q0, self.T_goal, self.boxes, self.held, self.margin = kin, q0, T_goal, boxes, held_points, margin
        dt = q0.dtype
        self.v_max = 0.6 * torch.tensor(JOINT_SPEED_LIMITS, dtype=dt)
        # the points the cost reads, one FK (`ChainPoints`): the grip site and its axes' tips (the goal's pose),
        # the arm frames' origins, the hand's box, the held object's points
        eye = torch.eye(3, dtype=dt)
        frames = ["grip_site"] * 4 + list(ARM_FRAMES) + ["hand"] * len(HAND_POINTS) + ["grip_site"] * len(held_points)
        local = torch.cat((torch.zeros(1, 3, dtype=dt), eye, torch.zeros(len(ARM_FRAMES), 3, dtype=dt),
                           torch.tensor(HAND_POINTS, dtype=dt), held_points.to(dt)))
        self.points = ChainPoints(kin, frames, local)
        self.radii = torch.cat((torch.full((2 * len(ARM_FRAMES) - 1,), ARM_RADIUS, dtype=dt),
                                torch.full((len(HAND_POINTS),), HAND_RADIUS, dtype=dt),
                                torch.full((len(held_points),), 0.01, dtype=dt)))
        self.terms: dict[str, Tensor] = {}

    def forward(self, Q: Tensor) -> Tensor:
        kin, B, F = self.kin, Q.shape[0], len(ARM_FRAMES)
        full = torch.cat((self.q0.expand(B, 1, 7), Q), dim=1)  # [B, N + 1, 7]
        x = self.points(Q)  # [B, N, 4 + F + 3 + H, 3]
        eef = x[:, -1, :4]  # the grip site and its axes' tips at the last waypoint
        # |R - R*|_F^2 column by column: the axes are the tips less the origin
        goal = ((eef[:, 0] - self.T_goal[:3, 3]) ** 2).sum(-1) / 0.005**2 \
            + ((eef[:, 1:] - eef[:, :1] - self.T_goal[:3, :3].T) ** 2).sum((-1, -2)) / 0.05**2
        acc = full[:, 2:] - 2 * full[:, 1:-1] + full[:, :-2]
        smooth = (acc**2).sum((-1, -2)) / 0.01**2
        lo, hi = kin.q_min + 0.05, kin.q_max - 0.05
        limits = ((Q - hi).clamp_min(0) ** 2 + (lo - Q).clamp_min(0) ** 2).sum((-1, -2)) / 0.01**2
        speed = (((full[:, 1:] - full[:, :-1]).abs() / DT - self.v_max).clamp_min(0) ** 2).sum((-1, -2)) / 0.1**2
        clear = torch.zeros(B, dtype=Q.dtype)
        if len(self.boxes[0]):
            # the last two waypoints are at the goal, which may lie close to the object it is about
            centres = x[:, :-2, 4:4 + F]
            pts = torch.cat((centres, 0.5 * (centres[..., 1:, :] + centres[..., :-1, :]), x[:, :-2, 4 + F:]), -2)
            clear = clearance(pts, self.radii, *self.boxes, self.margin).sum(-1)
        self.terms = {"goal": goal, "smooth": smooth, "limits": limits, "speed": speed, "clearance": clear}
        return goal + smooth + limits + speed + 100.0 * clear


def optimize(cost: TransitCost, Q_init: Tensor, iters: int = 100, lr: float = 0.02) -> tuple[Tensor, Tensor]:
    """Adam (torch.optim.Adam's update, its default betas and eps) on all B initialisations Q_init [B, N, 7] at
    once, the learning rate decaying exponentially to a tenth over `iters`; returns (Q [B, N, 7], cost [B]) at
    the end. Written out rather than torch.optim.Adam: the same arithmetic without the optimiser's per-step
    bookkeeping, nor its first construction in a process (which imports torch._dynamo: 1-2 s)."""
    b1, b2, eps = 0.9, 0.999, 1e-8
    gamma = 0.1 ** (1 / iters)
    Q = Q_init.clone().requires_grad_(True)
    m, v = torch.zeros_like(Q), torch.zeros_like(Q)
    step_lr = lr
    for k in range(1, iters + 1):
        (g,) = torch.autograd.grad(cost(Q).sum(), Q)
        with torch.no_grad():
            m.mul_(b1).add_(g, alpha=1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            denom = (v.sqrt() / (1 - b2**k) ** 0.5).add_(eps)
            Q.addcdiv_(m, denom, value=-step_lr / (1 - b1**k))
        step_lr *= gamma
    with torch.no_grad():
        return Q.detach(), cost(Q)


def warm_starts(poses: np.ndarray) -> np.ndarray:
    """[B, N, 4, 4]: the linear transit's poses [N, 4, 4] (row 0) and their lifted / sideways variants (INITS)."""
    s = np.sin(np.pi * np.arange(1, len(poses) + 1) / (len(poses) + 1))
    s[-1] = 0.0  # the goal stays where it is
    out = np.repeat(poses[None], len(INITS), axis=0).copy()
    for b, (lift, side) in enumerate(INITS):
        out[b, :, 2, 3] += lift * s
        out[b, :, 1, 3] += side * s
    return out
