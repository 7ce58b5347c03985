"""Source selection strategies (mgtorch/datagen/selection.py): the pose distance against hand computation,
the nearest-neighbour strategies statistically over many draws, the robot distance against the segment
transform (T_obj_now @ T_obj_src^-1 @ T_src_start, in the adapters' symmetric frame), and the registry."""

from __future__ import annotations

import numpy as np
import pytest

from mgtorch.adapt.registry import get_adapter
from mgtorch.datagen.selection import (
    SELECTION,
    SelectionContext,
    get_selection,
    nearest_symmetric_frame,
    pose_distance,
    transformed_start_poses,
)
from mgtorch.errors import UnknownNameError


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues in numpy (independent of mgtorch.geometry)."""
    n = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return rotation(rng.normal(size=3), rng.uniform(0.0, np.pi))


def test_pose_distance_matches_hand_computation() -> None:
    rng = np.random.default_rng(0)
    cur = pose(random_rotation(rng), rng.normal(size=3))
    dists = rng.uniform(0.0, 0.5, 6)
    angles = rng.uniform(0.0, np.pi - 1e-3, 6)
    units = rng.normal(size=(6, 3))
    units /= np.linalg.norm(units, axis=-1, keepdims=True)
    # source i: displaced by dists[i] along a unit vector, turned by angles[i] about a random axis
    src = np.stack([pose(rotation(rng.normal(size=3), a) @ cur[:3, :3], cur[:3, 3] + d * u)
                    for d, a, u in zip(dists, angles, units, strict=True)])
    for wp, wr in [(1.0, 1.0), (2.0, 0.5), (0.0, 1.0), (1.0, 0.0)]:
        np.testing.assert_allclose(pose_distance(src, cur, wp, wr), wp * dists + wr * angles, atol=1e-7)
    np.testing.assert_allclose(pose_distance(cur[None], cur, 1.0, 1.0), [0.0], atol=1e-7)


# distances of 8 candidates from the current pose (positions along x, same orientation): nearest 3 are 3, 1, 6
OFFSETS = np.array([0.5, 0.1, 0.7, 0.05, 0.3, 0.9, 0.2, 0.6])


def candidates(cur: np.ndarray) -> np.ndarray:
    return np.stack([pose(cur[:3, :3], cur[:3, 3] + [x, 0.0, 0.0]) for x in OFFSETS])


def context(strategy: str, nn_k: int, src: np.ndarray, cur: np.ndarray, **kw: float) -> SelectionContext:
    far = np.stack([pose(np.eye(3), [5.0, 5.0, 5.0])] * len(src))  # the pose the strategy must not look at
    if strategy == "nearest_neighbor_object":
        return SelectionContext(src, cur, far, np.eye(4), nn_k=nn_k, **kw)
    # every source saw the object where it is now: the segment transform is the identity, so the transformed
    # start poses are `src` themselves
    obj = pose(rotation([0.3, -1.0, 0.5], 0.7), [0.4, -0.2, 0.8])
    return SelectionContext(np.stack([obj] * len(src)), obj, src, cur, nn_k=nn_k, **kw)


def draw(strategy: str, ctx: SelectionContext, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    fn = get_selection(strategy)
    return np.array([fn(ctx, rng) for _ in range(n)])


NN = ["nearest_neighbor_object", "nearest_neighbor_robot_distance"]


@pytest.mark.parametrize("strategy", NN)
def test_nearest_neighbour_uniform_among_k_nearest(strategy: str) -> None:
    rng = np.random.default_rng(0)
    cur = pose(random_rotation(rng), rng.normal(size=3))
    n = 3000
    picks = draw(strategy, context(strategy, 3, candidates(cur), cur), n)
    values, counts = np.unique(picks, return_counts=True)
    assert set(values) == {3, 1, 6}
    # binomial std of a frequency is ~0.009 here; 0.05 is > 5 sigma
    np.testing.assert_allclose(counts / n, 1 / 3, atol=0.05)


@pytest.mark.parametrize("strategy", NN)
def test_nearest_neighbour_k1_and_k_beyond_candidates(strategy: str) -> None:
    rng = np.random.default_rng(1)
    cur = pose(random_rotation(rng), rng.normal(size=3))
    src = candidates(cur)
    assert set(draw(strategy, context(strategy, 1, src, cur), 50)) == {3}
    assert set(draw(strategy, context(strategy, 50, src, cur), 2000)) == set(range(len(src)))


@pytest.mark.parametrize("strategy", NN)
def test_nearest_neighbour_weights_rotation(strategy: str) -> None:
    rng = np.random.default_rng(2)
    cur = pose(random_rotation(rng), rng.normal(size=3))
    src = candidates(cur)
    src[0] = pose(rotation([0.0, 0.0, 1.0], 1.0) @ cur[:3, :3], cur[:3, 3] + [0.01, 0.0, 0.0])  # near but turned
    assert set(draw(strategy, context(strategy, 1, src, cur), 20)) == {3}
    assert set(draw(strategy, context(strategy, 1, src, cur, rot_weight=0.0), 20)) == {0}


def random_pose(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    return pose(random_rotation(rng), rng.normal(scale=scale, size=3))


def test_robot_distance_measures_the_start_transformed_into_the_current_scene() -> None:
    """Source 0 starts exactly at the current pose in its own scene, but its object stood 0.3 m away, so its
    transformed start is 0.3 m off; source 1 starts far away in its own scene and lands exactly on the current pose
    once transformed. MimicGen's rule picks 1 (the untransformed distance would pick 0)."""
    rng = np.random.default_rng(3)
    cur, obj_now = random_pose(rng), random_pose(rng)
    shift = pose(np.eye(3), [0.3, 0.0, 0.0])
    eef_1 = random_pose(rng, 1.0)
    src_obj = [shift @ obj_now, eef_1 @ np.linalg.inv(cur) @ obj_now]  # T_new = obj_now @ src_obj^-1 @ eef
    src_eef = [cur, eef_1]
    for _ in range(4):  # distractors at random places
        src_obj.append(random_pose(rng))
        src_eef.append(random_pose(rng))
    ctx = SelectionContext(np.stack(src_obj), obj_now, np.stack(src_eef), cur, nn_k=1)
    expected = np.stack([obj_now @ np.linalg.inv(o) @ e for o, e in zip(src_obj, src_eef, strict=True)])
    np.testing.assert_allclose(transformed_start_poses(ctx), expected, atol=1e-12)
    np.testing.assert_allclose(expected[1], cur, atol=1e-12)
    assert np.linalg.norm(expected[0][:3, 3] - cur[:3, 3]) > 0.1
    assert pose_distance(ctx.src_eef_poses, cur, 1.0, 1.0).argmin() == 0  # what the old rule chose
    assert set(draw("nearest_neighbor_robot_distance", ctx, 20)) == {1}
    # uniform among the nn_k nearest by the transformed distance
    d = pose_distance(expected, cur, 1.0, 1.0)
    ctx.nn_k = 3
    assert set(draw("nearest_neighbor_robot_distance", ctx, 300)) == set(np.argsort(d)[:3])


def test_robot_distance_uses_the_adapters_symmetric_frame() -> None:
    """Source 0 saw the cube a quarter turn from now and started on the current pose: with 4-fold symmetry the
    adapter transforms against the equivalent frame that undoes the turn, so its start stays on the current pose;
    without symmetry the quarter turn swings it away and source 1 (0.05 m off) is the nearer."""
    rng = np.random.default_rng(4)
    cur = random_pose(rng)
    obj_now = pose(rotation([0.0, 0.0, 1.0], 0.4), cur[:3, 3] + [0.1, 0.05, -0.2])
    quarter = pose(rotation([0.0, 0.0, 1.0], np.pi / 2), np.zeros(3))
    src_obj = np.stack([obj_now @ quarter, obj_now])
    src_eef = np.stack([cur, pose(cur[:3, :3], cur[:3, 3] + [0.0, 0.05, 0.0])])
    for symmetry, chosen in ((4, 0), (1, 1)):
        ctx = SelectionContext(src_obj, obj_now, src_eef, cur, nn_k=1, symmetry=symmetry)
        assert set(draw("nearest_neighbor_robot_distance", ctx, 20)) == {chosen}
    # the start poses are the first targets the transform adapter plans against the generator's frame choice
    src_obj = np.stack([random_pose(rng) for _ in range(5)])
    src_eef = np.stack([random_pose(rng) for _ in range(5)])
    ctx = SelectionContext(src_obj, obj_now, src_eef, cur, symmetry=4)
    adapter = get_adapter("transform")
    for j, start in enumerate(transformed_start_poses(ctx)):
        turn = nearest_symmetric_frame(obj_now, src_obj[j], 4)
        plan = adapter.plan(src_eef[j:j + 1], src_obj[j], obj_now @ turn, "cube", turn)
        np.testing.assert_allclose(start, plan.first_target(), atol=1e-12)


def test_robot_distance_without_reference_object_is_untransformed() -> None:
    cur = np.eye(4)
    ctx = SelectionContext(None, None, candidates(cur), cur, nn_k=1)
    np.testing.assert_array_equal(transformed_start_poses(ctx), candidates(cur))
    assert set(draw("nearest_neighbor_robot_distance", ctx, 20)) == {3}


def test_nearest_object_without_reference_object_falls_back_to_random() -> None:
    ctx = SelectionContext(None, None, candidates(np.eye(4)), np.eye(4), nn_k=1)
    assert set(draw("nearest_neighbor_object", ctx, 500)) == set(range(len(OFFSETS)))


@pytest.mark.parametrize("strategy", sorted(SELECTION))
def test_every_strategy_returns_a_valid_index(strategy: str) -> None:
    cur = np.eye(4)
    picks = draw(strategy, context(strategy, 3, candidates(cur), cur) if strategy in NN else
                 SelectionContext(candidates(cur), cur, candidates(cur), cur), 200)
    assert picks.dtype.kind == "i" and picks.min() >= 0 and picks.max() < len(OFFSETS)


def test_unknown_strategy_raises() -> None:
    with pytest.raises(UnknownNameError, match="unknown selection strategy 'nope'.*random"):
        get_selection("nope")
