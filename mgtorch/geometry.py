"""SE(3)/SO(3) on batched torch tensors.

Conventions (other modules rely on them):

- Quaternions are ``[..., 4]`` in **(x, y, z, w)** order, scalar LAST (as in scipy, robosuite and robomimic).
  ``quat_wxyz_to_xyzw`` / ``quat_xyzw_to_wxyz`` convert from/to scalar-first sources (e.g. MuJoCo).
- Rotations are ``[..., 3, 3]`` matrices acting on column vectors; axis-angle (rotation vector) is
  ``[..., 3]`` with the angle as its norm.
- Poses are ``[..., 4, 4]`` homogeneous matrices. ``T_a_b`` maps coordinates in frame ``b`` to frame ``a``,
  so ``T_world_eef = T_world_obj @ T_obj_eef``.

Every function broadcasts over leading dimensions, is differentiable, is pure torch and keeps the input's
dtype and device (float32 and float64). `mgtorch.geometry_np` is its numpy twin (the same names and conventions)
for the code that works on one pose at a time at every control step: the environment, controller, scripted
demonstrators and source selection.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "axis_angle_to_matrix",
    "axis_angle_to_quat",
    "heading",
    "interpolate_poses",
    "make_pose",
    "matrix_to_axis_angle",
    "matrix_to_quat",
    "pose_compose",
    "pose_from_frame",
    "pose_from_pos_quat",
    "pose_in_frame",
    "pose_inverse",
    "pose_to_pos_quat",
    "pose_to_pos_rot",
    "quat_conjugate",
    "quat_multiply",
    "quat_normalize",
    "quat_to_axis_angle",
    "quat_to_matrix",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "rotation_about_z",
    "rotation_angle",
    "rotation_angle_quat",
    "skew",
    "transform_points",
]

# Below this squared angle the closed forms divide ~0 by ~0; the Taylor series used instead are truncated
# at t^6, so their error (~t^8) is far below float64 resolution.
_SMALL_SQ = 1e-4
# Below this cosine (angle > ~2.5 rad) the log map reads the axis from the symmetric part of R, because
# the skew part shrinks like sin(angle) and loses relative precision.
_NEAR_PI_COS = -0.8


# ----------------------------------------------------------------------------------------- helpers


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix: ``skew(v) @ u == cross(v, u)``.

    Args:
        v: ``[..., 3]``.
    Returns:
        ``[..., 3, 3]`` skew-symmetric matrices.
    """
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    rows = (torch.stack((o, -z, y), -1), torch.stack((z, o, -x), -1), torch.stack((-y, x, o), -1))
    return torch.stack(rows, -2)


def _vee_half(R: Tensor) -> Tensor:
    """``[..., 3, 3] -> [..., 3]``: the vector of the skew part ``(R - R^T) / 2`` (= sin(angle) * axis)."""
    return 0.5 * torch.stack(
        (R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), -1
    )


def _cos_angle(R: Tensor) -> Tensor:
    """``[..., 3, 3] -> [...]``: cos of the rotation angle, ``(trace(R) - 1) / 2``."""
    return 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0)


def _eye(n: int, like: Tensor) -> Tensor:
    return torch.eye(n, dtype=like.dtype, device=like.device)


# ------------------------------------------------------------------------------------- quaternions


def quat_wxyz_to_xyzw(q: Tensor) -> Tensor:
    """Reorder ``[..., 4]`` quaternions from scalar-first (w, x, y, z) to scalar-last (x, y, z, w)."""
    return torch.cat((q[..., 1:], q[..., :1]), -1)


def quat_xyzw_to_wxyz(q: Tensor) -> Tensor:
    """Reorder ``[..., 4]`` quaternions from scalar-last (x, y, z, w) to scalar-first (w, x, y, z)."""
    return torch.cat((q[..., 3:], q[..., :3]), -1)


def quat_normalize(q: Tensor) -> Tensor:
    """Scale ``[..., 4]`` quaternions to unit norm (a zero quaternion stays zero instead of becoming NaN)."""
    norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    return q / norm.clamp_min(torch.finfo(q.dtype).tiny ** 0.5)


def quat_conjugate(q: Tensor) -> Tensor:
    """Conjugate ``[..., 4]`` (x, y, z, w) -> (-x, -y, -z, w); the inverse of a unit quaternion."""
    return torch.cat((-q[..., :3], q[..., 3:]), -1)


def quat_multiply(q1: Tensor, q2: Tensor) -> Tensor:
    """Hamilton product ``q1 * q2`` of ``[..., 4]`` (x, y, z, w) quaternions (broadcasts).

    Matches matrices: ``quat_to_matrix(quat_multiply(q1, q2)) == quat_to_matrix(q1) @ quat_to_matrix(q2)``.
    """
    x1, y1, z1, w1 = q1.unbind(-1)
    x2, y2, z2, w2 = q2.unbind(-1)
    return torch.stack(
        (
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ),
        -1,
    )


def quat_to_matrix(q: Tensor) -> Tensor:
    """Rotation matrices ``[..., 3, 3]`` from (x, y, z, w) quaternions ``[..., 4]``.

    Non-unit quaternions are treated as their normalised version (``q`` and ``-q`` give the same matrix).
    """
    x, y, z, w = q.unbind(-1)
    s = 2.0 / (q * q).sum(-1)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    rows = (
        torch.stack((1.0 - yy - zz, xy - wz, xz + wy), -1),
        torch.stack((xy + wz, 1.0 - xx - zz, yz - wx), -1),
        torch.stack((xz - wy, yz + wx, 1.0 - xx - yy), -1),
    )
    return torch.stack(rows, -2)


def matrix_to_quat(R: Tensor) -> Tensor:
    """Unit (x, y, z, w) quaternions ``[..., 4]`` with ``w >= 0`` from rotation matrices ``[..., 3, 3]``.

    Shepperd's method: each of the four candidate vectors below equals ``4 * q_i * q`` for one component
    ``q_i``; the one with the largest ``q_i^2`` (read from the diagonal) is well conditioned, so it is
    selected and normalised. No square root is taken, which keeps gradients finite everywhere.
    """
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # 4 x^2, 4 y^2, 4 z^2, 4 w^2 for a proper rotation.
    sq = torch.stack(
        (1.0 + r00 - r11 - r22, 1.0 - r00 + r11 - r22, 1.0 - r00 - r11 + r22, 1.0 + r00 + r11 + r22), -1
    )
    candidates = torch.stack(
        (
            torch.stack((sq[..., 0], r01 + r10, r02 + r20, r21 - r12), -1),  # = 4x * q
            torch.stack((r01 + r10, sq[..., 1], r12 + r21, r02 - r20), -1),  # = 4y * q
            torch.stack((r02 + r20, r12 + r21, sq[..., 2], r10 - r01), -1),  # = 4z * q
            torch.stack((r21 - r12, r02 - r20, r10 - r01, sq[..., 3]), -1),  # = 4w * q
        ),
        -2,
    )
    best = sq.argmax(-1, keepdim=True)[..., None].expand(*sq.shape[:-1], 1, 4)
    q = quat_normalize(candidates.gather(-2, best).squeeze(-2))
    return torch.where(q[..., 3:] < 0, -q, q)


# ----------------------------------------------------------------------------------------------- axis-angle


def _sq_norm_split(v: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(t2, small, t)`` for ``v [..., 3]``: squared norm, small-angle mask and a norm safe to divide by."""
    t2 = (v * v).sum(-1)
    small = t2 < _SMALL_SQ
    t = torch.where(small, torch.ones_like(t2), t2).sqrt()  # never sqrt(0): keeps the gradient finite
    return t2, small, t


def axis_angle_to_matrix(v: Tensor) -> Tensor:
    """so(3) exponential: rotation matrices ``[..., 3, 3]`` from rotation vectors ``[..., 3]``.

    Rodrigues ``R = I + a K + b K^2`` with ``K = skew(v)``, ``a = sin(t)/t``, ``b = (1 - cos t)/t^2``;
    near ``t = 0`` both coefficients come from their Taylor series, so values and gradients are exact at 0.
    """
    t2, small, t = _sq_norm_split(v)
    a = torch.where(small, 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)), torch.sin(t) / t)
    half = torch.sin(0.5 * t) / t  # b = 2 sin^2(t/2) / t^2 avoids the cancellation in 1 - cos t
    b = torch.where(small, 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)), 2.0 * half * half)
    K = skew(v)
    return _eye(3, v) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """so(3) logarithm: rotation vectors ``[..., 3]`` (angle in ``[0, pi]``) from rotations ``[..., 3, 3]``.

    The angle is ``atan2(|w|, cos)`` with ``w`` the vector of the skew part. Three regimes: small angles
    use the series of ``angle / sin(angle)`` in ``|w|^2``; generic angles use ``angle * w / |w|``;
    near pi the axis comes from the symmetric part ``(R + R^T)/2 - cos I = (1 - cos) n n^T`` (its largest
    column), with the sign chosen to agree with ``w`` (at exactly pi, where ``w = 0``, the largest component
    of the axis is positive).
    """
    w = _vee_half(R)
    c = _cos_angle(R)
    s2 = (w * w).sum(-1)
    small = (s2 < _SMALL_SQ) & (c > 0)
    near_pi = c < _NEAR_PI_COS
    generic = ~(small | near_pi)
    ones = torch.ones_like(s2)

    # asin(s)/s = 1 + s^2/6 + 3 s^4/40 + 5 s^6/112 + ...
    v_small = w * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * 5.0 / 112.0)))[..., None]

    s = torch.where(generic, s2, ones).sqrt()
    v_generic = w * (torch.atan2(s, c) / s)[..., None]

    sym = 0.5 * (R + R.transpose(-1, -2)) - c[..., None, None] * _eye(3, R)
    k = sym.diagonal(dim1=-2, dim2=-1).argmax(-1)
    col = sym.gather(-1, k[..., None, None].expand(*sym.shape[:-1], 1)).squeeze(-1)
    col_sq = torch.where(near_pi, (col * col).sum(-1), ones)
    axis = col / col_sq.sqrt()[..., None]
    axis = torch.where(((axis * w).sum(-1) < 0)[..., None], -axis, axis)
    s_pi = torch.where(near_pi, s2, ones).clamp_min(torch.finfo(R.dtype).tiny).sqrt()
    v_pi = axis * torch.atan2(s_pi, c)[..., None]

    return torch.where(small[..., None], v_small, torch.where(near_pi[..., None], v_pi, v_generic))


def axis_angle_to_quat(v: Tensor) -> Tensor:
    """Unit (x, y, z, w) quaternions ``[..., 4]`` from rotation vectors ``[..., 3]`` (series near angle 0)."""
    t2, small, t = _sq_norm_split(v)
    # sin(t/2)/t and cos(t/2) as series in t^2 for small t.
    sinc_half = torch.where(
        small, 0.5 - t2 / 48.0 * (1.0 - t2 / 80.0 * (1.0 - t2 / 168.0)), torch.sin(0.5 * t) / t
    )
    cos_half = torch.where(small, 1.0 - t2 / 8.0 * (1.0 - t2 / 48.0 * (1.0 - t2 / 120.0)), torch.cos(0.5 * t))
    return torch.cat((v * sinc_half[..., None], cos_half[..., None]), -1)


def quat_to_axis_angle(q: Tensor) -> Tensor:
    """Rotation vectors ``[..., 3]`` (angle in ``[0, pi]``) from (x, y, z, w) quaternions ``[..., 4]``.

    ``q`` and ``-q`` give the same result; the quaternion need not be unit.
    """
    q = torch.where(q[..., 3:] < 0, -q, q)
    xyz, w = q[..., :3], q[..., 3]
    s2 = (xyz * xyz).sum(-1)
    small = s2 < _SMALL_SQ * w * w
    ones = torch.ones_like(s2)
    # angle/s = 2 atan(s/w)/s = (2/w) * atan(x)/x with x = s/w; series 1 - x^2/3 + x^4/5 - x^6/7.
    w_safe = torch.where(small, w, ones)
    x2 = s2 / (w_safe * w_safe)
    scale_small = 2.0 / w_safe * (1.0 - x2 * (1.0 / 3.0 - x2 * (1.0 / 5.0 - x2 / 7.0)))
    s = torch.where(small, ones, s2).sqrt()
    scale = torch.where(small, scale_small, 2.0 * torch.atan2(s, w) / s)
    return xyz * scale[..., None]


def rotation_about_z(angle: Tensor) -> Tensor:
    """Rotations ``[..., 3, 3]`` by ``angle [...]`` (rad) about the z axis."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, one = torch.zeros_like(angle), torch.ones_like(angle)
    rows = (torch.stack((c, -s, o), -1), torch.stack((s, c, o), -1), torch.stack((o, o, one), -1))
    return torch.stack(rows, -2)


def heading(R: Tensor) -> Tensor:
    """``[...]``: the angle about world z of a frame's x axis, ``atan2(R[1, 0], R[0, 0])``, in ``(-pi, pi]``; the
    angle of `rotation_about_z` (and of any rotation whose x axis is not vertical, projected)."""
    return torch.atan2(R[..., 1, 0], R[..., 0, 0])


# ------------------------------------------------------------------------------------------- poses


def make_pose(pos: Tensor, rot: Tensor) -> Tensor:
    """Homogeneous poses ``[..., 4, 4]`` from positions ``[..., 3]`` and rotations ``[..., 3, 3]``."""
    batch = np.broadcast_shapes(pos.shape[:-1], rot.shape[:-2])  # torch.broadcast_shapes imports sympy (0.3 s)
    top = torch.cat((rot.expand(*batch, 3, 3), pos.expand(*batch, 3)[..., None]), -1)
    bottom = torch.zeros(*batch, 1, 4, dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat((top, bottom), -2)


def pose_to_pos_rot(T: Tensor) -> tuple[Tensor, Tensor]:
    """Split poses ``[..., 4, 4]`` into positions ``[..., 3]`` and rotations ``[..., 3, 3]``."""
    return T[..., :3, 3], T[..., :3, :3]


def pose_inverse(T: Tensor) -> Tensor:
    """Inverse of rigid poses ``[..., 4, 4]``: ``T_b_a`` from ``T_a_b``, via ``R^T`` and ``-R^T p``."""
    pos, rot = pose_to_pos_rot(T)
    rot_t = rot.transpose(-1, -2)
    return make_pose(-(rot_t @ pos[..., None])[..., 0], rot_t)


def pose_compose(*Ts: Tensor) -> Tensor:
    """Left-to-right product ``Ts[0] @ Ts[1] @ ...`` of poses ``[..., 4, 4]`` (leading dims broadcast).

    Frames chain like ``pose_compose(T_world_obj, T_obj_eef) -> T_world_eef``.
    """
    if not Ts:
        raise ValueError("pose_compose needs at least one pose.")
    return functools.reduce(torch.matmul, Ts)


def transform_points(T: Tensor, p: Tensor) -> Tensor:
    """Apply poses ``T_a_b [..., 4, 4]`` to points ``p_b [..., 3]``, giving ``p_a [..., 3]``.

    Leading dims broadcast; for ``N`` points under one pose per batch element pass ``T[..., None, :, :]``.
    """
    pos, rot = pose_to_pos_rot(T)
    return (rot @ p[..., None])[..., 0] + pos


def pose_in_frame(T_world_a: Tensor, T_world_frame: Tensor) -> Tensor:
    """Express pose ``a`` in another frame: ``T_frame_a = T_world_frame^-1 @ T_world_a`` (``[..., 4, 4]``)."""
    return pose_inverse(T_world_frame) @ T_world_a


def pose_from_frame(T_frame_a: Tensor, T_world_frame: Tensor) -> Tensor:
    """Back to world: ``T_world_a = T_world_frame @ T_frame_a`` ``[..., 4, 4]``; undoes ``pose_in_frame``."""
    return T_world_frame @ T_frame_a


def pose_from_pos_quat(pos: Tensor, quat_xyzw: Tensor) -> Tensor:
    """Poses ``[..., 4, 4]`` from positions ``[..., 3]`` and (x, y, z, w) quaternions ``[..., 4]``."""
    return make_pose(pos, quat_to_matrix(quat_xyzw))


def pose_to_pos_quat(T: Tensor) -> tuple[Tensor, Tensor]:
    """Positions ``[..., 3]`` and unit (x, y, z, w) quaternions ``[..., 4]`` with ``w >= 0`` from poses."""
    pos, rot = pose_to_pos_rot(T)
    return pos, matrix_to_quat(rot)


# --------------------------------------------------------------------------------------- distances


def rotation_angle(R1: Tensor, R2: Tensor) -> Tensor:
    """Geodesic angle ``[...]`` in ``[0, pi]`` between rotations ``[..., 3, 3]``: the angle of ``R1 R2^T``.

    ``atan2(|skew part|, trace part)`` stays accurate near 0 and pi, where ``acos`` loses half the digits.
    """
    rel = R1 @ R2.transpose(-1, -2)
    return torch.atan2(torch.linalg.vector_norm(_vee_half(rel), dim=-1), _cos_angle(rel))


def rotation_angle_quat(q1: Tensor, q2: Tensor) -> Tensor:
    """Geodesic angle ``[...]`` in ``[0, pi]`` between (x, y, z, w) quaternions ``[..., 4]`` (q ~ -q)."""
    rel = quat_multiply(q1, quat_conjugate(q2))
    return 2.0 * torch.atan2(torch.linalg.vector_norm(rel[..., :3], dim=-1), rel[..., 3].abs())


# ----------------------------------------------------------------------------------- interpolation


def interpolate_poses(T1: Tensor, T2: Tensor, num_steps: int) -> Tensor:
    """``num_steps`` poses from ``T1`` to ``T2`` (both included): ``[..., num_steps, 4, 4]``.

    Positions move linearly; rotations take equal steps about the fixed world-frame axis of ``R2 R1^T``:
    ``R_k = exp(k / (n - 1) * log(R2 R1^T)) R1``. The endpoints are returned exactly as given.
    """
    if not isinstance(num_steps, int) or num_steps < 2:
        raise ValueError(f"interpolate_poses needs num_steps >= 2 (both endpoints), got {num_steps!r}.")
    T1, T2 = torch.broadcast_tensors(T1, T2)
    (p1, R1), (p2, R2) = pose_to_pos_rot(T1), pose_to_pos_rot(T2)
    alpha = torch.linspace(0.0, 1.0, num_steps, dtype=T1.dtype, device=T1.device)[1:-1, None]
    delta = matrix_to_axis_angle(R2 @ R1.transpose(-1, -2))
    rot = axis_angle_to_matrix(alpha * delta[..., None, :]) @ R1[..., None, :, :]
    pos = p1[..., None, :] + alpha * (p2 - p1)[..., None, :]
    return torch.cat((T1[..., None, :, :], make_pose(pos, rot), T2[..., None, :, :]), -3)
