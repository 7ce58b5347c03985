"""Checks of mgtorch.kinematics against MuJoCo (FK, Jacobian), finite differences, autograd; IK via FK."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import pytorch_kinematics.mjcf as pk_mjcf
import torch

from mgtorch import geometry as g
from mgtorch.errors import UnknownNameError
from mgtorch.kinematics import (
    ARM_JOINTS,
    EEF_SITE,
    PANDA_SCENE_XML,
    KinematicsError,
    PandaKinematics,
    patch_pk_joint_type_map,
)

N_CONFIGS = 64
BODIES = ("link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(scope="module")
def kin() -> PandaKinematics:
    return PandaKinematics()


@pytest.fixture(scope="module")
def mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(PANDA_SCENE_XML))
    return model, mujoco.MjData(model)


def random_q(kin: PandaKinematics, n: int, seed: int = 0, margin: float = 0.0) -> torch.Tensor:
    """``[n, 7]`` float64 joints drawn uniformly within the limits shrunk by ``margin`` rad."""
    lo, hi = kin.q_min.double() + margin, kin.q_max.double() - margin
    u = torch.rand(n, 7, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return lo + (hi - lo) * u


def mujoco_reference(mj: tuple[mujoco.MjModel, mujoco.MjData], q: np.ndarray) -> dict[str, np.ndarray]:
    """MuJoCo's site pose, body poses and site Jacobian (arm columns) for each row of ``q [n, 7]``."""
    model, data = mj
    qadr = [model.joint(j).qposadr[0] for j in ARM_JOINTS]
    dofs = [model.joint(j).dofadr[0] for j in ARM_JOINTS]
    site = model.site(EEF_SITE).id
    bodies = [model.body(b).id for b in BODIES]
    out: dict[str, list[np.ndarray]] = {"pos": [], "rot": [], "jac": [], "body_pos": [], "body_rot": []}
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for row in q:
        mujoco.mj_resetData(model, data)
        data.qpos[qadr] = row
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        out["pos"].append(data.site_xpos[site].copy())
        out["rot"].append(data.site_xmat[site].reshape(3, 3).copy())
        out["jac"].append(np.vstack((jacp, jacr))[:, dofs])
        out["body_pos"].append(data.xpos[bodies].copy())
        out["body_rot"].append(data.xmat[bodies].reshape(-1, 3, 3).copy())
    return {k: np.stack(v) for k, v in out.items()}


# ------------------------------------------------------------------------------------ against MuJoCo


def test_fk_matches_mujoco(kin: PandaKinematics, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    q = random_q(kin, N_CONFIGS)
    ref = mujoco_reference(mj, q.numpy())
    T = kin(q).numpy()
    # float64 offsets rewritten from the MjModel: agreement is at rounding level, far inside 1e-6.
    assert np.abs(T[:, :3, 3] - ref["pos"]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - ref["rot"]).max() < 1e-9
    np.testing.assert_array_equal(T[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (N_CONFIGS, 4)))

    frames = kin.fk_frames(q, BODIES)
    for i, name in enumerate(BODIES):
        assert np.abs(frames[name][:, :3, 3].numpy() - ref["body_pos"][:, i]).max() < 1e-9, name
        assert np.abs(frames[name][:, :3, :3].numpy() - ref["body_rot"][:, i]).max() < 1e-9, name


def test_base_pose_and_limits_come_from_the_mjcf(kin: PandaKinematics, mj) -> None:
    model, _ = mj
    T_world_base = kin.fk_frames(random_q(kin, 3), ["link0"])["link0"]
    torch.testing.assert_close(T_world_base, kin.T_world_base.expand(3, 4, 4), rtol=0, atol=0)
    torch.testing.assert_close(kin.T_world_base[:3, 3], torch.tensor([-0.56, 0.0, 0.912], dtype=torch.float64))
    ranges = np.stack([model.joint(j).range for j in ARM_JOINTS], axis=1)
    np.testing.assert_array_equal(torch.stack((kin.q_min, kin.q_max)).numpy(), ranges)


def test_jacobian_matches_mj_jac_site(kin: PandaKinematics, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    q = random_q(kin, N_CONFIGS, seed=1)
    ref = mujoco_reference(mj, q.numpy())
    J, T = kin.jacobian_and_pose(q)
    assert J.shape == (N_CONFIGS, 6, 7)
    assert np.abs(J.numpy() - ref["jac"]).max() < 1e-9
    torch.testing.assert_close(T, kin(q), rtol=0, atol=0)


# ----------------------------------------------------------------------- against first principles


def test_jacobian_matches_autograd_of_fk(kin: PandaKinematics) -> None:
    """Linear rows are dp/dq; angular rows are the vee of (dR/dq_j) R^T (a world-frame angular velocity)."""
    q = random_q(kin, 8, seed=2)
    dT = torch.autograd.functional.jacobian(lambda x: kin(x).sum(0), q, vectorize=True)  # [4, 4, B, 7]
    dT = dT.permute(2, 3, 0, 1)  # [B, 7, 4, 4]
    R = kin(q)[:, None, :3, :3]
    W = dT[..., :3, :3] @ R.transpose(-1, -2)  # skew(J_w[:, j]) for each joint j
    J_w = torch.stack((W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]), -1).transpose(-1, -2)
    J = kin.jacobian(q)
    torch.testing.assert_close(J[:, :3], dT[..., :3, 3].transpose(-1, -2), rtol=0, atol=1e-12)
    torch.testing.assert_close(J[:, 3:], J_w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("analytical_grad", [True, False])
def test_fk_gradient_matches_central_differences(analytical_grad: bool) -> None:
    kin = PandaKinematics(analytical_grad=analytical_grad)
    q = random_q(kin, 16, seed=3)
    w = torch.randn(16, 4, 4, generator=torch.Generator().manual_seed(4), dtype=torch.float64)

    def loss(x: torch.Tensor) -> torch.Tensor:  # a scalar mixing every position and rotation entry
        return (kin(x) * w).sum()

    q_req = q.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(loss(q_req), q_req)
    h = 1e-6
    fd = torch.zeros_like(q)
    for j in range(7):
        step = torch.zeros_like(q)
        step[:, j] = h
        # rows are independent, so one batched difference per joint gives every row's partial derivative
        fd[:, j] = ((kin(q + step) - kin(q - step)) * w).sum((-1, -2)) / (2 * h)
    torch.testing.assert_close(grad, fd, rtol=0, atol=1e-7)


@pytest.mark.parametrize("analytical_grad", [True, False])
def test_gradcheck(analytical_grad: bool) -> None:
    kin = PandaKinematics(analytical_grad=analytical_grad)
    q = random_q(kin, 4, seed=5).requires_grad_(True)
    assert torch.autograd.gradcheck(kin, (q,))
    assert torch.autograd.gradcheck(lambda x: kin.fk_frames(x, ["link4", "hand"])["link4"], (q,))
    assert torch.autograd.gradcheck(kin.jacobian, (q,))
    if not analytical_grad:  # the analytical backward is first order only
        assert torch.autograd.gradgradcheck(lambda x: kin(x)[:, :3, 3], (q,))


def test_batched_and_single_calls_agree(kin: PandaKinematics) -> None:
    q = random_q(kin, 6, seed=6)
    T, J = kin(q), kin.jacobian(q)
    for i in range(len(q)):
        torch.testing.assert_close(kin(q[i]), T[i], rtol=0, atol=1e-15)  # unbatched [7] -> [4, 4]
        torch.testing.assert_close(kin.jacobian(q[i : i + 1])[0], J[i], rtol=0, atol=1e-15)
    torch.testing.assert_close(kin(q.reshape(2, 3, 7)), T.reshape(2, 3, 4, 4), rtol=0, atol=0)
    torch.testing.assert_close(kin.jacobian(q.reshape(3, 2, 7)), J.reshape(3, 2, 6, 7), rtol=0, atol=0)


# --------------------------------------------------------------------------------------------- IK


def test_ik_reaches_reachable_targets(kin: PandaKinematics) -> None:
    q_true = random_q(kin, N_CONFIGS, seed=7, margin=0.1)
    T_target = kin(q_true)
    noise = 0.05 * torch.randn(q_true.shape, generator=torch.Generator().manual_seed(8), dtype=torch.float64)
    q, pos_err, rot_err = kin.ik(T_target, q_true + noise)
    assert q.shape == (N_CONFIGS, 7) and pos_err.shape == rot_err.shape == (N_CONFIGS,)
    assert pos_err.max() < 1e-4 and rot_err.max() < 1e-3
    # the errors it reports are the errors of the q it returns
    T = kin(q)
    torch.testing.assert_close((T[:, :3, 3] - T_target[:, :3, 3]).norm(dim=-1), pos_err, rtol=0, atol=1e-12)
    angle = g.rotation_angle(T[:, :3, :3], T_target[:, :3, :3])
    torch.testing.assert_close(angle, rot_err, rtol=0, atol=1e-9)
    assert ((q >= kin.q_min) & (q <= kin.q_max)).all()


def test_ik_broadcasts_and_keeps_limits(kin: PandaKinematics) -> None:
    q0 = random_q(kin, 5, seed=9)
    T_far = kin(random_q(kin, 1, seed=10))[0].clone()
    T_far[:3, 3] += torch.tensor([3.0, 0.0, 0.0], dtype=torch.float64)  # out of reach: limits must hold
    res = kin.ik(T_far, q0, iters=30)
    assert res.q.shape == (5, 7) and res.pos_err.shape == (5,)
    assert ((res.q >= kin.q_min) & (res.q <= kin.q_max)).all()
    assert (res.pos_err > 1.0).all()
    # a start at the target returns at once with zero error
    q = random_q(kin, 3, seed=11, margin=0.1)
    res = kin.ik(kin(q), q)
    torch.testing.assert_close(res.q, q, rtol=0, atol=0)
    assert res.pos_err.max() < 1e-12


# ------------------------------------------------------------------------------- dtype and device


@pytest.mark.parametrize("device", DEVICES)
def test_float32_is_kept(device: str) -> None:
    kin64 = PandaKinematics()
    kin = PandaKinematics(dtype=torch.float32, device=device)
    q64 = random_q(kin64, 32, seed=12, margin=0.1)
    q = q64.to(dtype=torch.float32, device=device)
    T, J = kin(q), kin.jacobian(q)
    assert T.dtype == J.dtype == torch.float32 and T.device.type == J.device.type == device
    assert kin.fk_frames(q, ["hand"])["hand"].dtype == torch.float32
    torch.testing.assert_close(T.cpu().double(), kin64(q.cpu().double()), rtol=0, atol=1e-5)
    torch.testing.assert_close(J.cpu().double(), kin64.jacobian(q.cpu().double()), rtol=0, atol=1e-5)
    noise = 0.05 * torch.randn(q.shape, generator=torch.Generator().manual_seed(13)).to(device)
    res = kin.ik(T, q + noise, pos_tol=1e-5, rot_tol=1e-5)
    assert res.q.dtype == res.pos_err.dtype == torch.float32
    assert res.pos_err.max() < 1e-4 and res.rot_err.max() < 1e-3


def test_dtype_round_trip_is_lossless(kin: PandaKinematics) -> None:
    q = random_q(kin, 4, seed=14)
    back = PandaKinematics().to(torch.float32).to(torch.float64)
    torch.testing.assert_close(back(q), kin(q), rtol=0, atol=0)
    torch.testing.assert_close(back.q_max, kin.q_max, rtol=0, atol=0)


# ---------------------------------------------------------------------------------------- errors


def test_user_errors_are_explained(kin: PandaKinematics, tmp_path) -> None:
    with pytest.raises(KinematicsError, match="float32"):
        kin(torch.zeros(2, 7))
    with pytest.raises(KinematicsError, match=r"\[\.\.\., 7\]"):
        kin(torch.zeros(2, 9, dtype=torch.float64))
    with pytest.raises(UnknownNameError, match="left_finger"):
        kin.fk_frames(torch.zeros(7, dtype=torch.float64), ["left_finger"])
    with pytest.raises(KinematicsError, match="missing"):
        PandaKinematics(xml_file=tmp_path / "none.xml")


def test_joint_type_map_accepts_numpy_ints() -> None:
    patch_pk_joint_type_map()
    patch_pk_joint_type_map()  # idempotent
    assert pk_mjcf.JOINT_TYPE_MAP[np.int32(mujoco.mjtJoint.mjJNT_HINGE)] == "revolute"
    assert pk_mjcf.JOINT_TYPE_MAP[mujoco.mjtJoint.mjJNT_SLIDE] == "prismatic"
    with pytest.raises(KinematicsError, match="joint type"):
        pk_mjcf.JOINT_TYPE_MAP[np.int32(mujoco.mjtJoint.mjJNT_FREE)]
