"""Clearance of spheres from a scene's boxes, the costliest term of `datagen.transit=optimize`
(mgtorch/datagen/trajopt.py): a penalty and its gradient in one pass.

Every geom of the scene is its oriented bounding box (MuJoCo's geom_aabb in the geom's frame); a sphere of radius r
at x is penalised by relu(r + margin - sdf(x))^2 / margin^2 for each box, sdf the signed distance (`box_sdf`).
Over a transit's waypoints, spheres and boxes make 10^4-10^5 pairs, of which a few percent come near each other;
`clearance` drops the others first (a lower bound of the distance: they have no penalty and no gradient, so
nothing changes), then computes the penalty and its gradient with respect to the sphere centres in one forward
pass (the formulas autograd would chain through `box_sdf`, checked against it and against finite differences in
tests/test_trajopt.py); its backward only scales that gradient.
"""

from __future__ import annotations

import torch
from torch import Tensor

EPS = 1e-12  # inside the norm: its gradient at 0 is NaN; outside is exactly 0 only inside the box


def box_sdf(points: Tensor, T_world_box: Tensor, half: Tensor) -> Tensor:
    """Signed distance of points [..., P, 3] to G oriented boxes (T_world_box [G, 4, 4], half sizes [G, 3]):
    [..., P, G], negative inside."""
    R, t = T_world_box[:, :3, :3], T_world_box[:, :3, 3]
    local = torch.einsum("gji,...pgj->...pgi", R, points[..., :, None, :] - t)  # R_g^T (p - t_g)
    d = local.abs() - half
    outside = d.clamp_min(0.0)
    out_norm = torch.sqrt((outside * outside).sum(-1) + EPS) - 1e-6
    return out_norm + d.amax(-1).clamp_max(0.0)


class _ClearanceFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points: Tensor, radii: Tensor, T_world_box: Tensor, half: Tensor,  # type: ignore[override]
                margin: float) -> Tensor:
        lead, P = points.shape[:-2], points.shape[-2]
        X = points.reshape(-1, 3)
        r = radii.repeat(len(X) // P)  # [M]
        R, t = T_world_box[:, :3, :3], T_world_box[:, :3, 3]
        G = len(R)
        R_cat = R.permute(1, 0, 2).reshape(3, 3 * G)  # [R_1 .. R_G]
        # R_g^T (p - t_g) for every point and box in one product: p^T [R_1 .. R_G] - [t_1^T R_1 .. t_G^T R_G]
        local_all = (X @ R_cat).view(-1, G, 3) - (t[:, None, :] @ R)[:, 0]  # [M, G, 3]
        d_all = local_all.abs() - half
        # sdf >= max_k d_k (equal inside): a pair whose bound is beyond r + margin has no penalty and no
        # gradient; only the others (a few percent) are worked out
        m, g = torch.nonzero(d_all.amax(-1) < (r + margin)[:, None], as_tuple=True)
        local, d = local_all[m, g], d_all[m, g]  # [A, 3]
        outside = d.clamp_min(0.0)
        norm = torch.sqrt((outside * outside).sum(-1, keepdim=True) + EPS)
        inner, k = d.max(-1, keepdim=True)
        sdf = (norm - 1e-6 + inner.clamp_max(0.0))[:, 0]  # [A]
        pen = (r[m] + margin - sdf).clamp_min(0.0) / margin
        # d pen^2 / d local: -2 pen / margin times d sdf / d local, which is sign(local) times outside / |outside|
        # (outside the box) plus the one-hot of the largest d (inside, where d's max is < 0)
        d_sdf = outside / norm + torch.zeros_like(d).scatter_(-1, k, (inner < 0).to(d.dtype))
        g_local = torch.zeros_like(local_all)
        g_local[m, g] = (-2.0 / margin * pen)[:, None] * d_sdf * local.sign()
        ctx.save_for_backward((g_local.view(-1, 3 * G) @ R_cat.T).view(points.shape))  # d / d p = R_g d / d local
        per_point = torch.zeros_like(r).index_add_(0, m, pen * pen)
        return per_point.view(*lead, P).sum(-1)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        (g_points,) = ctx.saved_tensors
        return grad[..., None, None] * g_points, None, None, None, None


def clearance(points: Tensor, radii: Tensor, T_world_box: Tensor, half: Tensor, margin: float) -> Tensor:
    """sum over P spheres and G boxes of relu(r + margin - sdf)^2 / margin^2: points [..., P, 3] (the spheres'
    centres, the only input it differentiates), radii [P], boxes T_world_box [G, 4, 4] with half sizes [G, 3];
    returns [...]."""
    return _ClearanceFn.apply(points, radii, T_world_box, half, margin)
