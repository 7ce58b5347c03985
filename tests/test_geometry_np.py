"""mgtorch.geometry_np against its torch twin mgtorch.geometry (tests/test_geometry.py checks that one against first
principles): the same values for random poses, for angles at and near 0 and pi, for one pose and for batches; round
trips; and the conventions both document (quaternion order, angle range, the axis sign at pi)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mgtorch import geometry as g
from mgtorch import geometry_np as gn

ANGLES = [0.0, 1e-9, 1e-4, 1e-2, 0.5, 2.0, 2.6, 3.0, math.pi - 1e-3, math.pi - 1e-6, math.pi]
TWINS = sorted(set(gn.__all__) & set(g.__all__))


def torch_of(f: str, *args: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
    """The torch twin `f` applied to float64 copies of numpy inputs, back in numpy."""
    out = getattr(g, f)(*(torch.as_tensor(np.asarray(a, dtype=np.float64)) for a in args))
    return tuple(o.numpy() for o in out) if isinstance(out, tuple) else out.numpy()


def rotation_vectors(seed: int = 0) -> np.ndarray:
    """[N, 3]: every angle of ANGLES about fixed and random axes, then random vectors with angles up to pi."""
    rng = np.random.default_rng(seed)
    axes = np.concatenate([np.eye(3), rng.normal(size=(5, 3))])
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    fixed = (axes[:, None, :] * np.array(ANGLES)[None, :, None]).reshape(-1, 3)
    random = rng.normal(size=(64, 3))
    random *= rng.uniform(0, math.pi, (64, 1)) / np.linalg.norm(random, axis=-1, keepdims=True)
    return np.concatenate([fixed, random])


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    return gn.make_pose(rng.normal(size=(n, 3)), gn.quat_to_matrix(random_quats(n, seed)))


def same_rotation_vector(v1: np.ndarray, v2: np.ndarray, atol: float) -> bool:
    """Equal, except that at angle pi v and -v name the same rotation."""
    ok = np.abs(v1 - v2).max(-1) < atol
    at_pi = np.abs(np.linalg.norm(v2, axis=-1) - math.pi) < 1e-5
    return bool((ok | (at_pi & (np.abs(v1 + v2).max(-1) < atol))).all())


def test_every_twin_is_exported_by_both_modules() -> None:
    """Each geometry_np function beyond the twins is numpy-only by design (a quaternion sign rule the
    environment needs); everything else carries the torch module's name."""
    assert set(gn.__all__) - set(g.__all__) == {"quat_hemisphere"}
    assert all(callable(getattr(gn, name)) for name in gn.__all__)


@pytest.mark.parametrize("one", [False, True], ids=["batch", "single"])
def test_exp_and_log_match_torch_at_and_near_zero_and_pi(one: bool) -> None:
    """The single-rotation path (Python floats) and the batched path (ufuncs) both equal the torch twin."""
    v = rotation_vectors()
    R_ref = torch_of("axis_angle_to_matrix", v)
    R = np.stack([gn.axis_angle_to_matrix(x) for x in v]) if one else gn.axis_angle_to_matrix(v)
    np.testing.assert_allclose(R, R_ref, rtol=0, atol=1e-14)
    log_ref = torch_of("matrix_to_axis_angle", R_ref)
    log = np.stack([gn.matrix_to_axis_angle(x) for x in R_ref]) if one else gn.matrix_to_axis_angle(R_ref)
    np.testing.assert_allclose(log, log_ref, rtol=0, atol=1e-12)
    assert same_rotation_vector(log, v, atol=1e-9)  # the round trip, up to v ~ -v at pi
    assert (np.linalg.norm(log, axis=-1) <= math.pi + 1e-15).all()


def test_log_picks_the_angle_in_zero_pi_and_the_canonical_axis_at_pi() -> None:
    """A turn by 2 pi - t comes back as t about the flipped axis; at exactly pi (skew part 0) the largest
    component of the axis is positive, as in the torch twin."""
    axis = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(gn.matrix_to_axis_angle(gn.axis_angle_to_matrix(axis * (2 * np.pi - 0.4))),
                               -axis * 0.4, atol=1e-12)
    for n in (np.array([0.0, 0.0, -1.0]), np.array([-0.6, 0.0, 0.8]), np.array([1.0, -2.0, 2.0]) / 3.0):
        R = 2.0 * np.outer(n, n) - np.eye(3)  # a half turn about n, built without trigonometry
        for out in (gn.matrix_to_axis_angle(R), gn.matrix_to_axis_angle(R[None])[0]):
            assert np.linalg.norm(out) == pytest.approx(math.pi, abs=1e-15)
            assert out[np.argmax(np.abs(out))] > 0
            np.testing.assert_allclose(out, torch_of("matrix_to_axis_angle", R), atol=1e-14)


def test_exp_is_a_rotation_and_matches_the_textbook_formula() -> None:
    for v in rotation_vectors()[::7]:
        R = gn.axis_angle_to_matrix(v)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        t = np.linalg.norm(v)
        if t > 0:  # R = cos t I + sin t [n]x + (1 - cos t) n n^T
            n = v / t
            ref = math.cos(t) * np.eye(3) + math.sin(t) * gn.skew(n) + (1 - math.cos(t)) * np.outer(n, n)
            np.testing.assert_allclose(R, ref, atol=1e-14)


def test_quaternions_match_torch_and_round_trip() -> None:
    q = random_quats(200)
    R = gn.quat_to_matrix(q)
    np.testing.assert_allclose(R, torch_of("quat_to_matrix", q), atol=1e-15)
    back = gn.matrix_to_quat(R)  # w >= 0: q or -q
    assert (back[:, 3] >= 0).all()
    np.testing.assert_allclose(back, np.where(q[:, 3:] < 0, -q, q), atol=1e-14)
    np.testing.assert_allclose(back, torch_of("matrix_to_quat", R), atol=1e-15)
    for f in ("quat_conjugate", "quat_normalize", "quat_to_axis_angle", "quat_wxyz_to_xyzw", "quat_xyzw_to_wxyz"):
        np.testing.assert_allclose(getattr(gn, f)(q * 1.7), torch_of(f, q * 1.7), atol=1e-14, err_msg=f)
    p = random_quats(200, seed=1)
    np.testing.assert_allclose(gn.quat_multiply(q, p), torch_of("quat_multiply", q, p), atol=1e-15)
    np.testing.assert_allclose(gn.quat_to_matrix(gn.quat_multiply(q, p)), R @ gn.quat_to_matrix(p), atol=1e-14)
    v = rotation_vectors()
    np.testing.assert_allclose(gn.axis_angle_to_quat(v), torch_of("axis_angle_to_quat", v), atol=1e-15)
    assert same_rotation_vector(gn.quat_to_axis_angle(gn.axis_angle_to_quat(v)), v, atol=1e-9)
    np.testing.assert_array_equal(gn.quat_wxyz_to_xyzw([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])  # MuJoCo's order in
    np.testing.assert_array_equal(gn.quat_normalize(np.zeros(4)), np.zeros(4))  # zero stays zero, not NaN


def test_quat_hemisphere_keeps_the_rotation_and_takes_the_reference_side() -> None:
    q, ref = random_quats(100), random_quats(100, seed=3)
    out = gn.quat_hemisphere(q, ref)
    assert ((out * ref).sum(-1) >= 0).all()
    np.testing.assert_allclose(gn.quat_to_matrix(out), gn.quat_to_matrix(q), atol=1e-15)
    for one, r in zip(q[:10], ref[:10], strict=True):  # one quaternion: the same rule
        np.testing.assert_array_equal(gn.quat_hemisphere(one, r), out[np.flatnonzero((q == one).all(-1))[0]])


def test_poses_match_torch_and_satisfy_the_group_axioms() -> None:
    A, B, C = random_poses(50, 0), random_poses(50, 1), random_poses(50, 2)
    for f, args in [("pose_inverse", (A,)), ("pose_compose", (A, B, C)), ("pose_in_frame", (A, B)),
                    ("pose_from_frame", (A, B)), ("pose_to_pos_quat", (A,)), ("pose_to_pos_rot", (A,)),
                    ("make_pose", (A[:, :3, 3], B[:, :3, :3])), ("skew", (A[:, :3, 3],)),
                    ("rotation_angle", (A[:, :3, :3], B[:, :3, :3])), ("transform_points", (A, B[:, :3, 3])),
                    ("pose_from_pos_quat", (A[:, :3, 3], random_quats(50))), ("heading", (A[:, :3, :3],)),
                    ("rotation_angle_quat", (random_quats(50), random_quats(50, 4)))]:
        out, ref = getattr(gn, f)(*args), torch_of(f, *args)
        for o, r in zip(out if isinstance(out, tuple) else (out,), ref if isinstance(ref, tuple) else (ref,),
                        strict=True):
            np.testing.assert_allclose(o, r, rtol=0, atol=1e-13, err_msg=f)
    np.testing.assert_allclose(gn.pose_compose(A, gn.pose_inverse(A)), np.broadcast_to(np.eye(4), A.shape), atol=1e-13)
    np.testing.assert_allclose(gn.pose_compose(gn.pose_compose(A, B), C), gn.pose_compose(A, gn.pose_compose(B, C)),
                               atol=1e-12)
    np.testing.assert_allclose(gn.pose_from_frame(gn.pose_in_frame(A, B), B), A, atol=1e-12)
    one = gn.make_pose(A[0, :3, 3], A[0, :3, :3])  # the single-pose path and broadcasting give the same poses
    np.testing.assert_array_equal(one, A[0])
    assert gn.make_pose(np.zeros(3), A[:, :3, :3]).shape == (50, 4, 4)


def test_rotation_angle_keeps_its_digits_near_zero_and_pi() -> None:
    """atan2 of the skew and trace parts: 1e-9 rad and pi - 1e-7 come back to ~1e-16, where arccos of the trace
    gives 0 or loses half the digits."""
    for t in (1e-9, 1e-5, 0.3, math.pi - 1e-7, math.pi):
        R = gn.axis_angle_to_matrix(np.array([0.0, 0.0, t]))
        assert gn.rotation_angle(R, np.eye(3)) == pytest.approx(t, rel=1e-9, abs=1e-15)
    assert gn.rotation_angle(gn.axis_angle_to_matrix(np.array([1e-9, 0.0, 0.0])), np.eye(3)) > 0


def test_rotation_about_z_and_heading() -> None:
    angles = np.linspace(-math.pi + 1e-9, math.pi, 17)
    R = gn.rotation_about_z(angles)
    np.testing.assert_allclose(R, torch_of("rotation_about_z", angles), atol=1e-15)
    np.testing.assert_allclose(R, gn.axis_angle_to_matrix(angles[:, None] * [0.0, 0.0, 1.0]), atol=1e-14)
    np.testing.assert_allclose(gn.heading(R), angles, atol=1e-14)
    assert gn.rotation_about_z(0.3).shape == (3, 3) and isinstance(float(gn.heading(gn.rotation_about_z(0.3))), float)


def test_twins_broadcast_over_leading_dimensions() -> None:
    R = gn.quat_to_matrix(random_quats(12).reshape(3, 4, 4))
    assert gn.matrix_to_axis_angle(R).shape == (3, 4, 3)
    assert gn.rotation_angle(R[:, :1], R).shape == (3, 4)
    np.testing.assert_allclose(gn.matrix_to_axis_angle(R).reshape(12, 3), gn.matrix_to_axis_angle(R.reshape(12, 3, 3)))
    assert gn.make_pose(np.zeros((3, 1, 3)), R).shape == (3, 4, 4, 4)
    assert len(TWINS) >= 20
