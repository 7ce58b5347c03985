"""SE(3)/SO(3) in numpy: the twin of `mgtorch.geometry` for code that runs on single poses at every control step.

The names, shapes and conventions are those of `mgtorch.geometry` (its docstring is the reference): quaternions
``[..., 4]`` in (x, y, z, w) order, scalar last; rotations ``[..., 3, 3]`` acting on column vectors; axis-angle
``[..., 3]`` with the angle as its norm, in ``[0, pi]``; poses ``[..., 4, 4]`` with ``T_a_b`` mapping frame ``b``
to frame ``a``. Each function broadcasts over leading dimensions and returns float64 arrays; tests/test_geometry_np.py
checks every one against its torch twin. The environment, its controller, the scripted demonstrators and source
selection work on one pose at a time in numpy (a torch round trip would cost more than the math), so they use
this module; batched, differentiable work (adapters, kinematics, training) uses `mgtorch.geometry`.

Angles come from ``atan2(|sin part|, cos part)``, never ``arccos`` of a trace, which loses half the digits near
0 and pi. MuJoCo's own (w, x, y, z) quaternions are converted at the boundary with `quat_wxyz_to_xyzw`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "axis_angle_to_matrix",
    "axis_angle_to_quat",
    "heading",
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
    "quat_hemisphere",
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

# The same regime thresholds as mgtorch.geometry, so the twins take the same branch for the same input.
_SMALL_SQ = 1e-4
_NEAR_PI_COS = -0.8
_EYE3 = np.eye(3)
_EYE4 = np.eye(4)
# index arrays, not lists: numpy converts a list index anew at every call (five times the reorder's cost)
_WXYZ_TO_XYZW = np.array([1, 2, 3, 0])
_XYZW_TO_WXYZ = np.array([3, 0, 1, 2])


def _f64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


# ----------------------------------------------------------------------------------------- helpers


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[..., 3, 3]`` of ``v [..., 3]``: ``skew(v) @ u == cross(v, u)``."""
    v = _f64(v)
    K = np.zeros((*v.shape[:-1], 3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    K[..., 0, 1], K[..., 0, 2] = -z, y
    K[..., 1, 0], K[..., 1, 2] = z, -x
    K[..., 2, 0], K[..., 2, 1] = -y, x
    return K


def _vee_half(R: np.ndarray) -> np.ndarray:
    """``[..., 3, 3] -> [..., 3]``: the vector of the skew part ``(R - R^T) / 2`` (= sin(angle) * axis)."""
    return 0.5 * np.stack((R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), -1)


def _cos_angle(R: np.ndarray) -> np.ndarray:
    """``[..., 3, 3] -> [...]``: cos of the rotation angle, ``(trace(R) - 1) / 2``."""
    return 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)


# ------------------------------------------------------------------------------------- quaternions


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder ``[..., 4]`` quaternions from scalar-first (w, x, y, z), MuJoCo's order, to (x, y, z, w)."""
    return _f64(q).take(_WXYZ_TO_XYZW, axis=-1)  # take: a third of [..., idx]'s cost


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder ``[..., 4]`` quaternions from scalar-last (x, y, z, w) to scalar-first (w, x, y, z)."""
    return _f64(q).take(_XYZW_TO_WXYZ, axis=-1)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Scale ``[..., 4]`` quaternions to unit norm (a zero quaternion stays zero instead of becoming NaN)."""
    q = _f64(q)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.maximum(norm, np.finfo(np.float64).tiny ** 0.5)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``[..., 4]`` (x, y, z, w) -> (-x, -y, -z, w); the inverse of a unit quaternion."""
    q = _f64(q).copy()
    q[..., :3] *= -1.0
    return q


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 * q2`` of ``[..., 4]`` (x, y, z, w) quaternions (broadcasts); matches matrices:
    ``quat_to_matrix(quat_multiply(q1, q2)) == quat_to_matrix(q1) @ quat_to_matrix(q2)``."""
    x1, y1, z1, w1 = np.moveaxis(_f64(q1), -1, 0)
    x2, y2, z2, w2 = np.moveaxis(_f64(q2), -1, 0)
    return np.stack((w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                     w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2), -1)


def quat_hemisphere(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``q`` or ``-q`` (the same rotation) ``[..., 4]``, whichever lies on ``ref``'s side: ``dot(q, ref) >= 0``.

    Works in either component order, as long as ``q`` and ``ref`` share it."""
    q, ref = _f64(q), _f64(ref)
    if q.ndim == 1 and ref.ndim == 1:  # one observation per object per control step
        return -q if float(q @ ref) < 0 else q
    flip = (q * ref).sum(-1, keepdims=True) < 0
    return np.where(flip, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` from (x, y, z, w) quaternions ``[..., 4]`` (non-unit ones are treated
    as their normalised version; ``q`` and ``-q`` give the same matrix)."""
    q = _f64(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    s = 2.0 / (q * q).sum(-1)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = 1.0 - yy - zz, xy - wz, xz + wy
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = xy + wz, 1.0 - xx - zz, yz - wx
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = xz - wy, yz + wx, 1.0 - xx - yy
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit (x, y, z, w) quaternions ``[..., 4]`` with ``w >= 0`` from rotation matrices ``[..., 3, 3]``
    (Shepperd's method: of the four candidates ``4 q_i * q``, the one with the largest ``q_i^2``)."""
    R = _f64(R)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    sq = np.stack((1.0 + r00 - r11 - r22, 1.0 - r00 + r11 - r22, 1.0 - r00 - r11 + r22, 1.0 + r00 + r11 + r22), -1)
    candidates = np.stack((
        np.stack((sq[..., 0], r01 + r10, r02 + r20, r21 - r12), -1),  # = 4x * q
        np.stack((r01 + r10, sq[..., 1], r12 + r21, r02 - r20), -1),  # = 4y * q
        np.stack((r02 + r20, r12 + r21, sq[..., 2], r10 - r01), -1),  # = 4z * q
        np.stack((r21 - r12, r02 - r20, r10 - r01, sq[..., 3]), -1),  # = 4w * q
    ), -2)
    best = np.take_along_axis(candidates, sq.argmax(-1)[..., None, None], -2)[..., 0, :]
    q = quat_normalize(best)
    return np.where(q[..., 3:] < 0, -q, q)


# ----------------------------------------------------------------------------------------------- axis-angle


def axis_angle_to_matrix(v: np.ndarray) -> np.ndarray:
    """so(3) exponential: rotations ``[..., 3, 3]`` from rotation vectors ``[..., 3]`` (any angle).

    Rodrigues ``R = I + a K + b K^2``, ``K = skew(v)``, ``a = sin(t)/t``, ``b = (1 - cos t)/t^2`` (as
    ``2 sin^2(t/2) / t^2``, no cancellation), from their Taylor series near ``t = 0``."""
    v = _f64(v)
    if v.shape == (3,):
        return _exp_one(*v.tolist())
    t2 = (v * v).sum(-1)
    small = t2 < _SMALL_SQ
    t = np.sqrt(np.where(small, 1.0, t2))
    half = np.sin(0.5 * t) / t
    a = np.where(small, 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)), np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)), 2.0 * half * half)
    K = skew(v)
    return _EYE3 + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """so(3) logarithm: rotation vectors ``[..., 3]`` (angle in ``[0, pi]``) from rotations ``[..., 3, 3]``.

    The angle is ``atan2(|w|, cos)``, ``w`` the vector of the skew part; small angles scale ``w`` by the series
    of ``angle / sin(angle)``; near pi the axis is the largest column of the symmetric part
    ``(R + R^T)/2 - cos I = (1 - cos) n n^T``, signed to agree with ``w`` (at exactly pi the largest component of
    the axis is positive), as `mgtorch.geometry.matrix_to_axis_angle` does."""
    R = _f64(R)
    if R.shape == (3, 3):
        return _log_one(R.tolist())
    w = _vee_half(R)
    c = _cos_angle(R)
    s2 = (w * w).sum(-1)
    small = (s2 < _SMALL_SQ) & (c > 0)
    s = np.sqrt(np.where(small, 1.0, s2))
    # asin(s)/s = 1 + s^2/6 + 3 s^4/40 + 5 s^6/112 + ...
    scale = np.where(small, 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * 5.0 / 112.0)),
                     np.arctan2(s, c) / np.where(s > 0, s, 1.0))
    v = w * scale[..., None]
    near_pi = c < _NEAR_PI_COS
    if np.any(near_pi):  # the skew part shrinks like sin(angle) there: read the axis from the symmetric part
        sym = 0.5 * (R + np.swapaxes(R, -1, -2)) - c[..., None, None] * _EYE3
        k = np.diagonal(sym, axis1=-2, axis2=-1).argmax(-1)
        col = np.take_along_axis(sym, k[..., None, None], -1)[..., 0]
        axis = col / np.sqrt(np.where(near_pi, (col * col).sum(-1), 1.0))[..., None]
        axis = np.where(((axis * w).sum(-1) < 0)[..., None], -axis, axis)
        v = np.where(near_pi[..., None], axis * np.arctan2(np.sqrt(s2), c)[..., None], v)
    return v


# One rotation at a time (the controller, at every control step): the same formulas on Python floats, since numpy's
# per-call overhead on 3 or 9 numbers costs ten times the arithmetic (measured: 17 and 27 us per call through the
# batched code, 2.7 and 1.7 us here, about as fast as MuJoCo's own mju_quatIntegrate / mju_quat2Vel round trips).


def _exp_one(x: float, y: float, z: float) -> np.ndarray:
    """`axis_angle_to_matrix` of one rotation vector: ``I + a K + b K^2`` with ``K^2 = v v^T - t^2 I``."""
    t2 = x * x + y * y + z * z
    if t2 < _SMALL_SQ:
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0))
        b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0))
    else:
        t = math.sqrt(t2)
        half = math.sin(0.5 * t) / t
        a, b = math.sin(t) / t, 2.0 * half * half
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 + b * (x * x - t2), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 + b * (y * y - t2), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 + b * (z * z - t2)]])


def _log_one(R: list[list[float]]) -> np.ndarray:
    """`matrix_to_axis_angle` of one rotation, with its three regimes."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    s2 = wx * wx + wy * wy + wz * wz
    if c < _NEAR_PI_COS:
        sym = [[0.5 * (R[i][j] + R[j][i]) - (c if i == j else 0.0) for j in range(3)] for i in range(3)]
        k = max(range(3), key=lambda i: sym[i][i])  # the first of equal maxima, as argmax takes
        col = [sym[0][k], sym[1][k], sym[2][k]]
        norm = math.sqrt(col[0] * col[0] + col[1] * col[1] + col[2] * col[2])
        if col[0] * wx + col[1] * wy + col[2] * wz < 0:
            norm = -norm
        angle = math.atan2(math.sqrt(s2), c)
        return np.array([col[0] / norm * angle, col[1] / norm * angle, col[2] / norm * angle])
    if s2 < _SMALL_SQ and c > 0:
        scale = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * 5.0 / 112.0))
    else:
        s = math.sqrt(s2)
        scale = math.atan2(s, c) / s if s > 0 else 0.0
    return np.array([wx * scale, wy * scale, wz * scale])


def axis_angle_to_quat(v: np.ndarray) -> np.ndarray:
    """Unit (x, y, z, w) quaternions ``[..., 4]`` from rotation vectors ``[..., 3]`` (series near angle 0)."""
    v = _f64(v)
    t2 = (v * v).sum(-1)
    small = t2 < _SMALL_SQ
    t = np.sqrt(np.where(small, 1.0, t2))
    sinc_half = np.where(small, 0.5 - t2 / 48.0 * (1.0 - t2 / 80.0 * (1.0 - t2 / 168.0)), np.sin(0.5 * t) / t)
    cos_half = np.where(small, 1.0 - t2 / 8.0 * (1.0 - t2 / 48.0 * (1.0 - t2 / 120.0)), np.cos(0.5 * t))
    return np.concatenate((v * sinc_half[..., None], cos_half[..., None]), -1)


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Rotation vectors ``[..., 3]`` (angle in ``[0, pi]``) from (x, y, z, w) quaternions ``[..., 4]``; ``q`` and
    ``-q`` give the same result and ``q`` need not be unit."""
    q = _f64(q)
    q = np.where(q[..., 3:] < 0, -q, q)
    xyz, w = q[..., :3], q[..., 3]
    s2 = (xyz * xyz).sum(-1)
    small = s2 < _SMALL_SQ * w * w
    # angle/s = 2 atan(s/w)/s = (2/w) atan(x)/x with x = s/w; series 1 - x^2/3 + x^4/5 - x^6/7
    w_safe = np.where(small, w, 1.0)
    x2 = s2 / (w_safe * w_safe)
    s = np.sqrt(np.where(small, 1.0, s2))
    scale = np.where(small, 2.0 / w_safe * (1.0 - x2 * (1.0 / 3.0 - x2 * (1.0 / 5.0 - x2 / 7.0))),
                     2.0 * np.arctan2(s, w) / s)
    return xyz * scale[..., None]


def rotation_about_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotations ``[..., 3, 3]`` by ``angle [...]`` (rad) about the z axis."""
    a = _f64(angle)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def heading(R: np.ndarray) -> np.ndarray:
    """``[...]``: the angle about world z of a frame's x axis, ``atan2(R[1, 0], R[0, 0])``, in ``(-pi, pi]``; the
    angle of `rotation_about_z` (and of any rotation whose x axis is not vertical, projected)."""
    R = _f64(R)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


# ------------------------------------------------------------------------------------------- poses


def make_pose(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Homogeneous poses ``[..., 4, 4]`` from positions ``[..., 3]`` and rotations ``[..., 3, 3]``."""
    pos, rot = _f64(pos), _f64(rot)
    if pos.ndim == 1 and rot.ndim == 2:  # one pose, several per control step: skip the broadcasting set-up
        T = _EYE4.copy()
    else:
        T = np.zeros((*np.broadcast_shapes(pos.shape[:-1], rot.shape[:-2]), 4, 4))
        T[..., 3, 3] = 1.0
    T[..., :3, :3] = rot
    T[..., :3, 3] = pos
    return T


def pose_to_pos_rot(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split poses ``[..., 4, 4]`` into positions ``[..., 3]`` and rotations ``[..., 3, 3]`` (views)."""
    T = _f64(T)
    return T[..., :3, 3], T[..., :3, :3]


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid poses ``[..., 4, 4]``: ``T_b_a`` from ``T_a_b``, via ``R^T`` and ``-R^T p``."""
    pos, rot = pose_to_pos_rot(T)
    rot_t = np.swapaxes(rot, -1, -2)
    return make_pose(-(rot_t @ pos[..., None])[..., 0], rot_t)


def pose_compose(*Ts: np.ndarray) -> np.ndarray:
    """Left-to-right product ``Ts[0] @ Ts[1] @ ...`` of poses ``[..., 4, 4]`` (leading dims broadcast):
    ``pose_compose(T_world_obj, T_obj_eef) -> T_world_eef``."""
    if not Ts:
        raise ValueError("pose_compose needs at least one pose.")
    out = _f64(Ts[0])
    for T in Ts[1:]:
        out = out @ _f64(T)
    return out


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply poses ``T_a_b [..., 4, 4]`` to points ``p_b [..., 3]``, giving ``p_a [..., 3]``."""
    pos, rot = pose_to_pos_rot(T)
    return (rot @ _f64(p)[..., None])[..., 0] + pos


def pose_in_frame(T_world_a: np.ndarray, T_world_frame: np.ndarray) -> np.ndarray:
    """Express pose ``a`` in another frame: ``T_frame_a = T_world_frame^-1 @ T_world_a`` (``[..., 4, 4]``)."""
    return pose_inverse(T_world_frame) @ _f64(T_world_a)


def pose_from_frame(T_frame_a: np.ndarray, T_world_frame: np.ndarray) -> np.ndarray:
    """Back to world: ``T_world_a = T_world_frame @ T_frame_a`` ``[..., 4, 4]``; undoes ``pose_in_frame``."""
    return _f64(T_world_frame) @ _f64(T_frame_a)


def pose_from_pos_quat(pos: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Poses ``[..., 4, 4]`` from positions ``[..., 3]`` and (x, y, z, w) quaternions ``[..., 4]``."""
    return make_pose(pos, quat_to_matrix(quat_xyzw))


def pose_to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``[..., 3]`` and unit (x, y, z, w) quaternions ``[..., 4]`` with ``w >= 0`` from poses."""
    pos, rot = pose_to_pos_rot(T)
    return pos.copy(), matrix_to_quat(rot)


# --------------------------------------------------------------------------------------- distances


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Geodesic angle ``[...]`` in ``[0, pi]`` between rotations ``[..., 3, 3]``: the angle of ``R1 R2^T``,
    ``atan2(|skew part|, trace part)`` (accurate near 0 and pi, where ``arccos`` loses half the digits)."""
    rel = _f64(R1) @ np.swapaxes(_f64(R2), -1, -2)
    return np.arctan2(np.linalg.norm(_vee_half(rel), axis=-1), _cos_angle(rel))


def rotation_angle_quat(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Geodesic angle ``[...]`` in ``[0, pi]`` between (x, y, z, w) quaternions ``[..., 4]`` (q ~ -q)."""
    rel = quat_multiply(q1, quat_conjugate(q2))
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))
