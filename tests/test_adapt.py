"""Adaptation methods (mgtorch/adapt/): MimicGen's segment transform against an independent numpy computation
and its invariant (the end-effector keeps its pose relative to the object), batching, float64 gradcheck, the
adapter registry walked name by name, and the `adapt` config group (`adapt.frame` for dmp).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mgtorch.adapt.dmp_adapter import DMPAdapter
from mgtorch.adapt.registry import ADAPTERS, adapter_from_config, get_adapter
from mgtorch.adapt.transform import SegmentTransform
from mgtorch.datagen.config import AdaptConfig, GenerateConfig
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError, UnknownNameError
from mgtorch.geometry import axis_angle_to_matrix


def random_poses(rng: np.random.Generator, *shape: int) -> np.ndarray:
    """Uniform random rotations (QR of a Gaussian, det fixed to +1) and Gaussian translations: [*shape, 4, 4]."""
    Q, Rr = np.linalg.qr(rng.normal(size=(*shape, 3, 3)))
    Q = Q * np.sign(np.diagonal(Rr, axis1=-2, axis2=-1))[..., None, :]
    Q[np.linalg.det(Q) < 0, :, 0] *= -1.0
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = Q
    T[..., :3, 3] = rng.normal(size=(*shape, 3))
    T[..., 3, 3] = 1.0
    return T


def assert_rigid(T: np.ndarray, atol: float = 1e-9) -> None:
    R = T[..., :3, :3]
    np.testing.assert_allclose(R.swapaxes(-1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)
    np.testing.assert_array_equal(T[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], T.shape[:-2] + (4,)))


def transform(T_src: np.ndarray, T_obj_src: np.ndarray, T_obj_now: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return SegmentTransform()(torch.from_numpy(T_src), torch.from_numpy(T_obj_src),
                                  torch.from_numpy(T_obj_now)).numpy()


# ----------------------------------------------------------------------------------- segment transform


def test_segment_transform_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    B, T = 3, 5
    T_src, T_obj_src, T_obj_now = random_poses(rng, B, T), random_poses(rng, B), random_poses(rng, B)
    out = transform(T_src, T_obj_src, T_obj_now)
    assert out.shape == (B, T, 4, 4)
    expected = np.stack([[T_obj_now[b] @ np.linalg.inv(T_obj_src[b]) @ T_src[b, t] for t in range(T)]
                         for b in range(B)])
    np.testing.assert_allclose(out, expected, atol=1e-12)
    assert_rigid(out)


def test_segment_transform_keeps_pose_relative_to_object() -> None:
    rng = np.random.default_rng(1)
    T_src, T_obj_src, T_obj_now = random_poses(rng, 2, 7), random_poses(rng, 2), random_poses(rng, 2)
    out = transform(T_src, T_obj_src, T_obj_now)
    rel_now = np.linalg.inv(T_obj_now)[:, None] @ out
    rel_src = np.linalg.inv(T_obj_src)[:, None] @ T_src
    np.testing.assert_allclose(rel_now, rel_src, atol=1e-12)


def test_segment_transform_identity_when_object_did_not_move() -> None:
    rng = np.random.default_rng(2)
    T_src, T_obj = random_poses(rng, 2, 6), random_poses(rng, 2)
    np.testing.assert_allclose(transform(T_src, T_obj, T_obj.copy()), T_src, atol=1e-12)


def test_segment_transform_batched_equals_per_item() -> None:
    rng = np.random.default_rng(3)
    B, T = 4, 9
    T_src, T_obj_src, T_obj_now = random_poses(rng, B, T), random_poses(rng, B), random_poses(rng, B)
    batched = transform(T_src, T_obj_src, T_obj_now)
    for b in range(B):
        single = transform(T_src[b:b + 1], T_obj_src[b:b + 1], T_obj_now[b:b + 1])[0]
        np.testing.assert_allclose(batched[b], single, atol=1e-14)


def test_segment_transform_keeps_dtype() -> None:
    rng = np.random.default_rng(4)
    args = [torch.from_numpy(x).float() for x in (random_poses(rng, 2, 3), random_poses(rng, 2),
                                                   random_poses(rng, 2))]
    out = SegmentTransform()(*args)
    assert out.dtype == torch.float32 and out.shape == (2, 3, 4, 4)


def _pose_from_params(t: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """[B, 4, 4] SE(3) poses from translations t [B, 3] and rotation vectors w [B, 3]."""
    top = torch.cat((axis_angle_to_matrix(w), t[..., None]), -1)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=t.dtype).expand(*t.shape[:-1], 1, 4)
    return torch.cat((top, bottom), -2)


def test_segment_transform_gradcheck_float64() -> None:
    rng = np.random.default_rng(5)
    B, T = 2, 3
    T_src = torch.from_numpy(random_poses(rng, B, T))
    T_obj_src = torch.from_numpy(random_poses(rng, B))
    t_now = torch.tensor(rng.normal(size=(B, 3)), requires_grad=True)
    w_now = torch.tensor(rng.normal(size=(B, 3)), requires_grad=True)
    module = SegmentTransform()

    def f_now(t: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return module(T_src, T_obj_src, _pose_from_params(t, w))

    assert torch.autograd.gradcheck(f_now, (t_now, w_now), eps=1e-6, atol=1e-6)

    t_src = torch.tensor(rng.normal(size=(B, 3)), requires_grad=True)
    w_src = torch.tensor(rng.normal(size=(B, 3)), requires_grad=True)
    T_obj_now = _pose_from_params(t_now, w_now).detach()

    def f_src(t: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return module(T_src, _pose_from_params(t, w), T_obj_now)

    assert torch.autograd.gradcheck(f_src, (t_src, w_src), eps=1e-6, atol=1e-6)


def test_segment_transform_translation_gradient_is_identity() -> None:
    """p_new = R_now p_rel + t_now, so d p_new / d t_now = I for every step of the segment."""
    rng = np.random.default_rng(6)
    T_src = torch.from_numpy(random_poses(rng, 1, 4))
    T_obj_src = torch.from_numpy(random_poses(rng, 1))
    w = torch.tensor(rng.normal(size=(1, 3)))
    t = torch.tensor(rng.normal(size=(1, 3)))
    jac = torch.autograd.functional.jacobian(
        lambda t_: SegmentTransform()(T_src, T_obj_src, _pose_from_params(t_, w))[..., :3, 3], t)
    # jac [1, 4, 3, 1, 3]: step k's position wrt the translation
    for k in range(4):
        torch.testing.assert_close(jac[0, k, :, 0, :], torch.eye(3, dtype=torch.float64))


# ------------------------------------------------------------------------------------------- registry


@pytest.fixture(scope="module")
def scene() -> tuple[ManipulationEnv, np.ndarray, np.ndarray, np.ndarray]:
    """A stack env in the scene of seed 1, cube A's pose in the scene of seed 0, and a smooth [20, 4, 4]
    source segment of targets above the table."""
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    T_obj_src = env.object_pose("cubeA")
    env.reset(seed=1)
    T_obj_now = env.object_pose("cubeA")
    start = env.last_target
    steps = 20
    R_step = axis_angle_to_matrix(torch.tensor([0.0, 0.0, 0.02], dtype=torch.float64)).numpy()
    targets = np.repeat(start[None], steps, axis=0)
    for k in range(1, steps):
        targets[k, :3, :3] = R_step @ targets[k - 1, :3, :3]
        targets[k, :3, 3] = targets[k - 1, :3, 3] + [0.002, -0.001, -0.003]
    return env, targets, T_obj_src, T_obj_now


@pytest.mark.parametrize("name", sorted(ADAPTERS))
def test_every_adapter_plans_rigid_targets(name: str, scene) -> None:
    env, targets, T_obj_src, T_obj_now = scene
    adapter = get_adapter(name)
    for obj_src, obj_now, obj in ((T_obj_src, T_obj_now, "cubeA"), (None, None, None)):
        plan = adapter.plan(targets.copy(), obj_src, obj_now, obj)
        assert len(plan) == len(targets)
        first = np.asarray(plan.first_target())
        assert first.shape == (4, 4)
        assert_rigid(first)
        for k in range(len(plan)):
            T = np.asarray(plan.target(k, env))
            assert T.shape == (4, 4) and np.isfinite(T).all()
            assert_rigid(T)


def test_replay_returns_source_targets_unchanged(scene) -> None:
    env, targets, T_obj_src, T_obj_now = scene
    plan = get_adapter("replay").plan(targets.copy(), T_obj_src, T_obj_now, "cubeA")
    np.testing.assert_array_equal(np.stack([plan.target(k, env) for k in range(len(plan))]), targets)
    np.testing.assert_array_equal(plan.first_target(), targets[0])


def test_transform_adapter_maps_targets_and_replays_without_object(scene) -> None:
    env, targets, T_obj_src, T_obj_now = scene
    adapter = get_adapter("transform")
    plan = adapter.plan(targets.copy(), T_obj_src, T_obj_now, "cubeA")
    expected = T_obj_now @ np.linalg.inv(T_obj_src) @ targets
    np.testing.assert_allclose(np.stack([plan.target(k, env) for k in range(len(plan))]), expected, atol=1e-12)
    np.testing.assert_allclose(plan.first_target(), expected[0], atol=1e-12)
    plan = adapter.plan(targets.copy(), None, None, None)  # a subtask without a reference object
    np.testing.assert_array_equal(np.stack([plan.target(k, env) for k in range(len(plan))]), targets)


def test_unknown_adapter_raises() -> None:
    with pytest.raises(UnknownNameError, match="unknown adaptation method 'nope'.*replay.*transform"):
        get_adapter("nope")


# ---------------------------------------------------------------------------------------------- config


@pytest.mark.parametrize("name", sorted(ADAPTERS))
def test_every_adapter_builds_from_its_config(name: str) -> None:
    assert isinstance(adapter_from_config(AdaptConfig(name=name)), ADAPTERS[name])


def test_dmp_frame_comes_from_the_config_and_unknown_frames_are_refused() -> None:
    assert AdaptConfig().frame == "object"
    for frame in ("object", "world"):
        adapter = adapter_from_config(AdaptConfig(name="dmp", frame=frame))
        assert isinstance(adapter, DMPAdapter) and adapter.frame == frame
    with pytest.raises(ConfigError, match=r"adapt\.frame='sideways'.*\['object', 'world'\]"):
        AdaptConfig(name="dmp", frame="sideways")
    with pytest.raises(ConfigError, match=r"adapt\.frame='sideways'"):
        DMPAdapter(frame="sideways")


def test_generate_config_composes_adapt_frame() -> None:
    """`python generate.py adapt=dmp adapt.frame=...` through Hydra's composition and the typed schema."""
    from hydra import compose, initialize_config_dir

    import generate  # noqa: F401  (registers the schema, as the entry point does)
    from mgtorch.cli import to_typed

    conf = str(Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = to_typed(compose("generate", overrides=["adapt=dmp", "adapt.frame=world"]), GenerateConfig)
        assert (cfg.adapt.name, cfg.adapt.frame) == ("dmp", "world")
        assert to_typed(compose("generate", overrides=["adapt=dmp"]), GenerateConfig).adapt.frame == "object"
        with pytest.raises(ConfigError, match=r"adapt\.frame='sideways'"):
            to_typed(compose("generate", overrides=["adapt=dmp", "adapt.frame=sideways"]), GenerateConfig)
