"""Checks of mgtorch.geometry against first principles: closed forms, group axioms, round trips, gradcheck."""

from __future__ import annotations

import math

import pytest
import torch

from mgtorch import geometry as g
from mgtorch import rotation6d as r6

DTYPES = [torch.float32, torch.float64]
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
ANGLES = [0.0, 1e-8, 1e-4, 0.5, 2.0, 3.0, math.pi - 1e-6, math.pi]


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def rand_quat(*shape: int, dtype: torch.dtype = torch.float64, seed: int = 0) -> torch.Tensor:
    return g.quat_normalize(torch.randn(*shape, 4, generator=_gen(seed), dtype=dtype))


def rand_rot(*shape: int, dtype: torch.dtype = torch.float64, seed: int = 0) -> torch.Tensor:
    return g.quat_to_matrix(rand_quat(*shape, dtype=dtype, seed=seed))


def rand_pose(*shape: int, dtype: torch.dtype = torch.float64, seed: int = 0) -> torch.Tensor:
    pos = torch.randn(*shape, 3, generator=_gen(seed + 100), dtype=dtype)
    return g.make_pose(pos, rand_rot(*shape, dtype=dtype, seed=seed))


def unit(v: list[float]) -> torch.Tensor:
    t = torch.tensor(v, dtype=torch.float64)
    return t / t.norm()


def rot_ref(axis: torch.Tensor, angle: float) -> torch.Tensor:
    """Rotation about a unit axis written out entry by entry (textbook formula)."""
    x, y, z = axis.tolist()
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return torch.tensor(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ],
        dtype=torch.float64,
    )


def quat_ref(axis: torch.Tensor, angle: float) -> torch.Tensor:
    """(x, y, z, w) = (sin(angle/2) * axis, cos(angle/2))."""
    return torch.cat((axis * math.sin(angle / 2), torch.tensor([math.cos(angle / 2)], dtype=torch.float64)))


def axis_angle_cases() -> torch.Tensor:
    """Rotation vectors with the angles in ANGLES about several axes, plus random ones: [N, 3] float64."""
    axes = [unit([1, 0, 0]), unit([0, 1, 0]), unit([0, 0, 1]), unit([1, -2, 3]), unit([-0.3, 0.2, -0.9])]
    fixed = [a * ang for a in axes for ang in ANGLES]
    random = torch.randn(64, 3, generator=_gen(1), dtype=torch.float64)
    random = random / random.norm(dim=-1, keepdim=True) * torch.rand(64, 1, generator=_gen(2)) * math.pi
    return torch.cat((torch.stack(fixed), random.double()))


def same_rotation_vector(v1: torch.Tensor, v2: torch.Tensor, atol: float) -> bool:
    """Equal, except that at angle pi the vectors v and -v name the same rotation."""
    ok = (v1 - v2).abs().amax(-1) < atol
    at_pi = (v2.norm(dim=-1) - math.pi).abs() < 1e-9
    ok = ok | (at_pi & ((v1 + v2).abs().amax(-1) < atol))
    return bool(ok.all())


# ------------------------------------------------------------------------------------- quaternions


def test_quat_to_matrix_matches_rodrigues() -> None:
    for axis, angle in [(unit([0, 0, 1]), 0.7), (unit([1, 2, 3]), 2.5), (unit([-1, 0.5, 0.1]), math.pi)]:
        torch.testing.assert_close(g.quat_to_matrix(quat_ref(axis, angle)), rot_ref(axis, angle))
    a = 0.3  # about z: the textbook planar rotation
    Rz = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]).double()
    q = torch.tensor([0, 0, math.sin(a / 2), math.cos(a / 2)])
    torch.testing.assert_close(g.quat_to_matrix(q), Rz.float())


def test_matrix_to_quat_matches_reference_on_every_branch() -> None:
    # Angles near pi about each axis force each Shepperd branch (x, y, z); small angles force the w branch.
    cases = [(unit([1, 0, 0]), 3.0), (unit([0, 1, 0]), 3.1), (unit([0, 0, 1]), math.pi)]
    cases += [(unit([1, 2, 3]), 0.4), (unit([2, -1, 0.5]), 2.9), (unit([0.1, 0.2, -1]), 1e-6)]
    for axis, angle in cases:
        torch.testing.assert_close(g.matrix_to_quat(rot_ref(axis, angle)), quat_ref(axis, angle))
    torch.testing.assert_close(
        g.matrix_to_quat(torch.diag(torch.tensor([1.0, -1.0, -1.0]))), torch.tensor([1.0, 0.0, 0.0, 0.0])
    )


def test_quat_matrix_round_trips() -> None:
    q = rand_quat(256)
    q_canon = torch.where(q[..., 3:] < 0, -q, q)
    torch.testing.assert_close(g.matrix_to_quat(g.quat_to_matrix(q)), q_canon)
    R = rand_rot(256, seed=3)
    torch.testing.assert_close(g.quat_to_matrix(g.matrix_to_quat(R)), R)
    out = g.matrix_to_quat(R)
    assert (out[..., 3] >= 0).all()
    torch.testing.assert_close(out.norm(dim=-1), torch.ones(256, dtype=torch.float64))


def test_q_and_minus_q_give_same_matrix_and_non_unit_is_normalised() -> None:
    q = rand_quat(32)
    torch.testing.assert_close(g.quat_to_matrix(q), g.quat_to_matrix(-q))
    torch.testing.assert_close(g.quat_to_matrix(q), g.quat_to_matrix(3.7 * q))


def test_quat_multiply_matches_matrix_product_and_group_axioms() -> None:
    q1, q2, q3 = rand_quat(16, seed=1), rand_quat(16, seed=2), rand_quat(16, seed=3)
    M = g.quat_to_matrix
    torch.testing.assert_close(M(g.quat_multiply(q1, q2)), M(q1) @ M(q2))
    torch.testing.assert_close(
        g.quat_multiply(g.quat_multiply(q1, q2), q3), g.quat_multiply(q1, g.quat_multiply(q2, q3))
    )
    identity = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64).expand(16, 4)
    torch.testing.assert_close(g.quat_multiply(q1, g.quat_conjugate(q1)), identity)
    torch.testing.assert_close(g.quat_multiply(identity, q2), q2)


def test_quat_order_conversions() -> None:
    wxyz = torch.tensor([0.9, 0.1, 0.2, 0.3])
    xyzw = g.quat_wxyz_to_xyzw(wxyz)
    torch.testing.assert_close(xyzw, torch.tensor([0.1, 0.2, 0.3, 0.9]))
    torch.testing.assert_close(g.quat_xyzw_to_wxyz(xyzw), wxyz)


def test_quat_normalize() -> None:
    q = torch.randn(10, 4, generator=_gen(4), dtype=torch.float64) * 5
    torch.testing.assert_close(g.quat_normalize(q).norm(dim=-1), torch.ones(10, dtype=torch.float64))
    assert torch.isfinite(g.quat_normalize(torch.zeros(4))).all()


# ----------------------------------------------------------------------------------------------- axis-angle


def test_exp_matches_matrix_exponential_and_is_a_rotation() -> None:
    v = axis_angle_cases()
    R = g.axis_angle_to_matrix(v)
    torch.testing.assert_close(R, torch.linalg.matrix_exp(g.skew(v)))
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(len(v), dtype=torch.float64))


def test_exp_log_round_trip_including_zero_and_pi() -> None:
    v = axis_angle_cases()
    back = g.matrix_to_axis_angle(g.axis_angle_to_matrix(v))
    assert same_rotation_vector(back, v, atol=1e-9)
    assert (back.norm(dim=-1) <= math.pi + 1e-12).all()
    R = rand_rot(128, seed=5)
    torch.testing.assert_close(g.axis_angle_to_matrix(g.matrix_to_axis_angle(R)), R)


def test_log_near_pi_sign_follows_skew_part_and_exact_pi_is_canonical() -> None:
    axis = unit([0.2, -0.5, 0.8])
    for angle in [math.pi - 1e-6, math.pi - 1e-3, 2.8]:
        v = g.matrix_to_axis_angle(rot_ref(axis, angle))
        torch.testing.assert_close(v, axis * angle, atol=1e-9, rtol=0)
        v = g.matrix_to_axis_angle(rot_ref(-axis, angle))
        torch.testing.assert_close(v, -axis * angle, atol=1e-9, rtol=0)
    v = g.matrix_to_axis_angle(torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=torch.float64)))
    torch.testing.assert_close(v, torch.tensor([0.0, math.pi, 0.0], dtype=torch.float64))


def test_axis_angle_quat_consistent_with_matrices() -> None:
    v = axis_angle_cases()
    q = g.axis_angle_to_quat(v)
    torch.testing.assert_close(q.norm(dim=-1), torch.ones(len(v), dtype=torch.float64))
    torch.testing.assert_close(g.quat_to_matrix(q), g.axis_angle_to_matrix(v))
    assert same_rotation_vector(g.quat_to_axis_angle(q), v, atol=1e-9)
    assert same_rotation_vector(g.quat_to_axis_angle(-q), v, atol=1e-9)
    torch.testing.assert_close(g.quat_to_axis_angle(2.0 * q), g.quat_to_axis_angle(q))


def test_float32_round_trips_near_zero_and_pi() -> None:
    v = axis_angle_cases().float()
    back = g.matrix_to_axis_angle(g.axis_angle_to_matrix(v))
    torch.testing.assert_close(g.axis_angle_to_matrix(back), g.axis_angle_to_matrix(v), atol=1e-5, rtol=0)
    small = v.norm(dim=-1) < 1e-3
    torch.testing.assert_close(back[small], v[small], atol=1e-9, rtol=1e-4)
    assert torch.isfinite(back).all()


def test_skew_is_cross_product() -> None:
    a, b = torch.randn(2, 8, 3, generator=_gen(6), dtype=torch.float64)
    torch.testing.assert_close((g.skew(a) @ b[..., None])[..., 0], torch.linalg.cross(a, b))


# ------------------------------------------------------------------------------------------- poses


def test_pose_group_axioms() -> None:
    A, B, C = rand_pose(8, seed=1), rand_pose(8, seed=2), rand_pose(8, seed=3)
    eye = torch.eye(4, dtype=torch.float64).expand(8, 4, 4)
    AB_C, A_BC = g.pose_compose(g.pose_compose(A, B), C), g.pose_compose(A, g.pose_compose(B, C))
    torch.testing.assert_close(AB_C, A_BC)
    torch.testing.assert_close(g.pose_compose(A, B, C), A @ B @ C)
    torch.testing.assert_close(g.pose_compose(A, g.pose_inverse(A)), eye)
    torch.testing.assert_close(g.pose_compose(g.pose_inverse(A), A), eye)
    torch.testing.assert_close(g.pose_inverse(A), torch.linalg.inv(A))
    torch.testing.assert_close(g.pose_compose(eye, A), A)
    with pytest.raises(ValueError):
        g.pose_compose()


def test_pose_construction_and_points() -> None:
    T = rand_pose(5, seed=7)
    pos, rot = g.pose_to_pos_rot(T)
    torch.testing.assert_close(g.make_pose(pos, rot), T)
    torch.testing.assert_close(T[..., 3, :], torch.tensor([0, 0, 0, 1.0], dtype=torch.float64).expand(5, 4))
    p_quat, q = g.pose_to_pos_quat(T)
    torch.testing.assert_close(g.pose_from_pos_quat(p_quat, q), T)
    pts = torch.randn(5, 3, generator=_gen(8), dtype=torch.float64)
    homog = torch.cat((pts, torch.ones(5, 1, dtype=torch.float64)), -1)
    torch.testing.assert_close(g.transform_points(T, pts), (T @ homog[..., None])[..., :3, 0])
    cloud = torch.randn(5, 7, 3, generator=_gen(9), dtype=torch.float64)
    assert g.transform_points(T[:, None], cloud).shape == (5, 7, 3)


def test_pose_in_frame_and_back() -> None:
    T_world_a, T_world_frame = rand_pose(6, seed=10), rand_pose(6, seed=11)
    T_frame_a = g.pose_in_frame(T_world_a, T_world_frame)
    torch.testing.assert_close(T_frame_a, torch.linalg.inv(T_world_frame) @ T_world_a)
    torch.testing.assert_close(g.pose_from_frame(T_frame_a, T_world_frame), T_world_a)


# --------------------------------------------------------------------------------------- distances


def test_rotation_angle_known_values_and_precision() -> None:
    R1 = rand_rot(4, seed=12)
    axis = unit([1, -1, 2])
    for angle in [1e-7, 0.3, 2.0, math.pi - 1e-7, math.pi]:
        R2 = rot_ref(axis, angle) @ R1
        expected = torch.full((4,), angle, dtype=torch.float64)
        torch.testing.assert_close(g.rotation_angle(R2, R1), expected, atol=1e-13, rtol=1e-7)
        torch.testing.assert_close(g.rotation_angle(R1, R2), expected, atol=1e-13, rtol=1e-7)
        q1, q2 = g.matrix_to_quat(R1), g.matrix_to_quat(R2)
        torch.testing.assert_close(g.rotation_angle_quat(q2, q1), expected, atol=1e-13, rtol=1e-7)
        torch.testing.assert_close(g.rotation_angle_quat(-q2, q1), expected, atol=1e-13, rtol=1e-7)
    ang = g.rotation_angle(rand_rot(100, seed=13), rand_rot(100, seed=14))
    assert ((ang >= 0) & (ang <= math.pi)).all()


# ----------------------------------------------------------------------------------- interpolation


def test_interpolation_endpoints_and_constant_step() -> None:
    T1, T2 = rand_pose(3, seed=15), rand_pose(3, seed=16)
    n = 7
    path = g.interpolate_poses(T1, T2, n)
    assert path.shape == (3, n, 4, 4)
    torch.testing.assert_close(path[:, 0], T1)
    torch.testing.assert_close(path[:, -1], T2)
    pos, rot = g.pose_to_pos_rot(path)
    alpha = torch.linspace(0, 1, n, dtype=torch.float64)[:, None]
    torch.testing.assert_close(pos, T1[:, None, :3, 3] + alpha * (T2 - T1)[:, None, :3, 3])
    total = g.rotation_angle(T2[:, :3, :3], T1[:, :3, :3])
    steps = g.rotation_angle(rot[:, 1:], rot[:, :-1])
    torch.testing.assert_close(steps, (total / (n - 1))[:, None].expand(3, n - 1))
    # Every step is the same world-frame rotation (a geodesic, not merely equal angles).
    rel = rot[:, 1:] @ rot[:, :-1].transpose(-1, -2)
    torch.testing.assert_close(rel, rel[:, :1].expand_as(rel))
    torch.testing.assert_close(g.interpolate_poses(T1, T2, 2), torch.stack((T1, T2), 1))
    for bad in [1, 0, -3]:
        with pytest.raises(ValueError):
            g.interpolate_poses(T1, T2, bad)


def test_interpolation_of_identical_poses_is_constant() -> None:
    T = rand_pose(2, seed=17)
    path = g.interpolate_poses(T, T, 5)
    torch.testing.assert_close(path, T[:, None].expand(2, 5, 4, 4))


# ------------------------------------------------------------------------------------ broadcasting


def test_broadcasting_over_leading_dims() -> None:
    A, B = rand_pose(2, 1, seed=18), rand_pose(1, 3, seed=19)
    out = g.pose_compose(A, B)
    assert out.shape == (2, 3, 4, 4)
    torch.testing.assert_close(out[1, 2], A[1, 0] @ B[0, 2])
    q1, q2 = rand_quat(2, 1, seed=20), rand_quat(1, 3, seed=21)
    qq = g.quat_multiply(q1, q2)
    assert qq.shape == (2, 3, 4)
    torch.testing.assert_close(qq[1, 2], g.quat_multiply(q1[1, 0], q2[0, 2]))
    R1, R2 = A[..., :3, :3], B[..., :3, :3]
    assert g.rotation_angle(R1, R2).shape == (2, 3)
    assert g.rotation_angle_quat(q1, q2).shape == (2, 3)
    assert g.pose_in_frame(A, B).shape == (2, 3, 4, 4)
    assert g.pose_from_frame(A, B).shape == (2, 3, 4, 4)
    assert g.make_pose(torch.zeros(2, 1, 3, dtype=torch.float64), R2).shape == (2, 3, 4, 4)
    assert g.transform_points(A, torch.zeros(1, 3, 3, dtype=torch.float64)).shape == (2, 3, 3)
    path = g.interpolate_poses(A, B, 4)
    assert path.shape == (2, 3, 4, 4, 4)
    torch.testing.assert_close(path[1, 2], g.interpolate_poses(A[1, 0], B[0, 2], 4))
    assert g.axis_angle_to_matrix(torch.zeros(2, 5, 3)).shape == (2, 5, 3, 3)
    assert g.matrix_to_axis_angle(R2).shape == (1, 3, 3)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_dtype_and_device_kept(dtype: torch.dtype, device: str) -> None:
    q = rand_quat(4, dtype=dtype).to(device)
    v = torch.randn(4, 3, generator=_gen(22), dtype=dtype).to(device)
    R = g.quat_to_matrix(q)
    T = g.make_pose(v, R)
    outputs = [
        R, T, g.matrix_to_quat(R), g.quat_multiply(q, q), g.quat_conjugate(q), g.quat_normalize(q),
        g.quat_wxyz_to_xyzw(q), g.quat_xyzw_to_wxyz(q), g.axis_angle_to_matrix(v), g.matrix_to_axis_angle(R),
        g.axis_angle_to_quat(v), g.quat_to_axis_angle(q), *g.pose_to_pos_rot(T), g.pose_inverse(T),
        g.pose_compose(T, T, T), g.transform_points(T, v), g.pose_in_frame(T, T), g.pose_from_frame(T, T),
        g.rotation_angle(R, R), g.rotation_angle_quat(q, q), g.interpolate_poses(T, T.flip(0), 3),
        g.pose_from_pos_quat(v, q), *g.pose_to_pos_quat(T), g.skew(v),
    ]  # fmt: skip
    for out in outputs:
        assert out.dtype == dtype and out.device.type == device
        assert torch.isfinite(out).all()


# --------------------------------------------------------------------------------------- gradients


def test_gradcheck_float64() -> None:
    def check(fn, *inputs: torch.Tensor) -> None:  # noqa: ANN001
        args = tuple(x.detach().clone().requires_grad_(True) for x in inputs)
        assert torch.autograd.gradcheck(fn, args, eps=1e-6, atol=1e-6)

    check(g.quat_to_matrix, torch.randn(3, 4, generator=_gen(23), dtype=torch.float64))
    check(g.matrix_to_quat, rand_rot(3, seed=24))
    v = torch.randn(3, 3, generator=_gen(25), dtype=torch.float64)
    check(g.axis_angle_to_matrix, v)
    check(g.axis_angle_to_matrix, torch.zeros(2, 3, dtype=torch.float64))
    check(g.axis_angle_to_matrix, torch.full((2, 3), 1e-5, dtype=torch.float64))
    check(g.axis_angle_to_quat, torch.cat((v, torch.zeros(1, 3, dtype=torch.float64))))
    check(g.quat_to_axis_angle, rand_quat(3, seed=26))
    # Log map away from pi, on generic angles and on small ones (Taylor branch).
    check(g.matrix_to_axis_angle, g.axis_angle_to_matrix(v / v.norm(dim=-1, keepdim=True) * 2.0))
    check(g.matrix_to_axis_angle, g.axis_angle_to_matrix(v * 1e-3))
    check(g.matrix_to_axis_angle, g.axis_angle_to_matrix(unit([1, 2, -1]) * 2.9))
    check(g.pose_inverse, rand_pose(3, seed=27))
    check(g.pose_compose, rand_pose(3, seed=28), rand_pose(3, seed=29), rand_pose(3, seed=30))
    check(g.rotation_angle, rand_rot(3, seed=31), rand_rot(3, seed=32))
    check(g.rotation_angle_quat, rand_quat(3, seed=33), rand_quat(3, seed=34))
    check(lambda a, b: g.interpolate_poses(a, b, 4), rand_pose(2, seed=35), rand_pose(2, seed=36))


def test_gradients_finite_at_identity_and_zero() -> None:
    v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R = g.axis_angle_to_matrix(v)
    jac = torch.autograd.functional.jacobian(g.axis_angle_to_matrix, v.detach())
    for i in range(3):  # d exp(v) / d v_i at 0 is the generator skew(e_i)
        torch.testing.assert_close(jac[..., i], g.skew(torch.eye(3, dtype=torch.float64)[i]))
    R.sum().backward()
    assert torch.isfinite(v.grad).all()
    eye = torch.eye(3, dtype=torch.float64, requires_grad=True)
    g.matrix_to_axis_angle(eye).sum().backward()
    assert torch.isfinite(eye.grad).all()
    flip = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)).requires_grad_(True)
    g.matrix_to_axis_angle(flip).sum().backward()
    assert torch.isfinite(flip.grad).all()


def test_rot6d_round_trip_and_gram_schmidt() -> None:
    R = rand_rot(200)
    d6 = r6.matrix_to_rot6d(R)
    assert d6.shape == (200, 6)
    assert torch.equal(d6[:, :3], R[:, :, 0]) and torch.equal(d6[:, 3:], R[:, :, 1])
    assert torch.allclose(r6.rot6d_to_matrix(d6), R, atol=1e-12)
    # any non-parallel pair maps to a proper rotation whose first column is along the first vector and whose
    # second column lies in the plane of the two (Zhou et al.'s Gram-Schmidt map)
    raw = torch.randn(200, 6, generator=_gen(3), dtype=torch.float64) * 3.0
    M = r6.rot6d_to_matrix(raw)
    assert torch.allclose(M.transpose(-1, -2) @ M, torch.eye(3, dtype=torch.float64).expand(200, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(M), torch.ones(200, dtype=torch.float64), atol=1e-12)
    a, b = raw[:, :3], raw[:, 3:]
    assert torch.allclose(M[:, :, 0], a / a.norm(dim=-1, keepdim=True), atol=1e-12)
    normal = torch.linalg.cross(a, b)
    assert (M[:, :, 1] * normal).sum(-1).abs().max() < 1e-9 * normal.norm(dim=-1).max()
    assert bool(((M[:, :, 1] * b).sum(-1) > 0).all())
    assert torch.allclose(r6.rot6d_to_matrix(2.5 * raw), M, atol=1e-12)  # scale-free
    assert torch.autograd.gradcheck(r6.rot6d_to_matrix, (raw[:4].clone().requires_grad_(),))
