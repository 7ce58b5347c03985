"""transit=optimize's computation (mgtorch/chain_points.py, mgtorch/datagen/{clearance,trajopt}.py): the FK of its
points against pytorch-kinematics' frames, the clearance against autograd through `box_sdf`, both gradients against
finite differences (gradcheck, float64), the optimiser against the reference it replaced (the same costs on fixed
inputs), and the warm start from a plan against MuJoCo's collision check."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from mgtorch.chain_points import ChainPoints
from mgtorch.datagen.clearance import box_sdf, clearance
from mgtorch.datagen.collision import ConfigChecker
from mgtorch.datagen.config import DatagenConfig
from mgtorch.datagen.feasibility import kinematics, solve_targets
from mgtorch.datagen.planning import densify
from mgtorch.datagen.trajopt import TransitCost, optimize
from mgtorch.datagen.trajopt_reference import ReferenceCost, reference_optimize
from mgtorch.datagen.transit import MAX_EEF_STEP, MAX_JOINT_STEP, held_points, optimize_paths, resample, scene_boxes
from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError
from mgtorch.geometry import quat_to_matrix
from mgtorch.kinematics import PandaKinematics

F64 = torch.float64


@pytest.fixture(scope="module")
def kin() -> PandaKinematics:
    return PandaKinematics(analytical_grad=False)


def _random_q(kin: PandaKinematics, shape: tuple[int, ...], seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return kin.q_min + (kin.q_max - kin.q_min) * torch.rand(*shape, 7, generator=g, dtype=F64)


def test_chain_points_are_pytorch_kinematics_frames_and_their_gradient_is_exact(kin: PandaKinematics) -> None:
    names = kin.frame_names[1:]
    frames = [n for n in names for _ in range(2)] + ["grip_site", "link4"]  # runs of a frame, and a frame again
    local = 0.1 * torch.randn(len(frames), 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    pts = ChainPoints(kin, frames, local)
    q = _random_q(kin, (4, 3), seed=2)
    T = kin.fk_frames(q)
    expected = torch.stack([T[f][..., :3, :3] @ local[i] + T[f][..., :3, 3] for i, f in enumerate(frames)], -2)
    assert torch.allclose(pts(q), expected, atol=1e-12, rtol=0)
    W = torch.randn(4, 3, len(frames), 3, generator=torch.Generator().manual_seed(3), dtype=F64)
    assert torch.autograd.gradcheck(lambda x: (pts(x) * W).sum(), (q.clone().requires_grad_(True),))
    with pytest.raises(ValueError, match="one frame of"):
        ChainPoints(kin, ["elbow"], local[:1])


def _boxes(seed: int, G: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    T = torch.eye(4, dtype=F64).repeat(G, 1, 1)
    quat = torch.randn(G, 4, generator=g, dtype=F64)
    T[:, :3, :3] = quat_to_matrix(quat / quat.norm(dim=-1, keepdim=True))
    T[:, :3, 3] = 0.1 * torch.randn(G, 3, generator=g, dtype=F64)
    return T, 0.02 + 0.1 * torch.rand(G, 3, generator=g, dtype=F64)


def test_clearance_is_the_penalty_of_box_sdf_with_its_gradient() -> None:
    T, half = _boxes(0)
    g = torch.Generator().manual_seed(1)
    radii = 0.05 * torch.rand(20, generator=g, dtype=F64)
    # spread so that some spheres are clear of every box, some touch one, some sit inside
    pts = (0.3 * torch.randn(4, 5, 20, 3, generator=g, dtype=F64)).requires_grad_(True)

    def by_autograd(p: torch.Tensor) -> torch.Tensor:
        pen = (radii[:, None] + 0.03 - box_sdf(p, T, half)).clamp_min(0) / 0.03
        return (pen**2).sum((-1, -2))

    ref = by_autograd(pts)
    near = (box_sdf(pts, T, half) < radii[:, None] + 0.03).float().mean()
    assert 0.02 < float(near) < 0.5, "the case mixes active and inactive pairs"
    got = clearance(pts, radii, T, half, 0.03)
    assert torch.allclose(got, ref, atol=1e-12, rtol=1e-12)
    W = torch.randn(4, 5, generator=g, dtype=F64)
    g_ref = torch.autograd.grad((ref * W).sum(), pts)[0]
    g_got = torch.autograd.grad((clearance(pts, radii, T, half, 0.03) * W).sum(), pts)[0]
    assert torch.allclose(g_got, g_ref, atol=1e-9, rtol=1e-9)
    few = pts[:2, :2].detach().clone().requires_grad_(True)  # finite differences on a part (each input costs two)
    assert torch.autograd.gradcheck(lambda p: clearance(p, radii, T, half, 0.03), (few,))


@pytest.fixture(scope="module")
def square_env() -> ManipulationEnv:
    return ManipulationEnv(task="square", variant="D0_obstacle")


def test_the_optimiser_reaches_the_reference_costs_on_fixed_inputs(square_env: ManipulationEnv) -> None:
    """The nut held over the raised post's side: every term active; the fast cost and Adam against autograd through
    pytorch-kinematics and torch.optim.Adam, from the same initialisations (40 iterations: the reference is slow)."""
    env = square_env
    env.reset(seed=1)
    kin = kinematics(str(env.task.xml_file), analytical_grad=False)
    chk = ConfigChecker(env)
    chk.setup("nut")  # the nut as if held where it lies: 90 points in the grip-site frame
    boxes, held = scene_boxes(chk), held_points(chk)
    q0 = torch.as_tensor(env.data.qpos[env.arm_qpos].copy())
    T_goal = torch.as_tensor(env.eef_pose())
    T_goal[:2, 3] = torch.as_tensor(env.object_pose("peg")[:2, 3])
    T_goal[2, 3] += 0.15
    reach = solve_targets(kin, np.linspace(env.eef_pose(), T_goal.numpy(), 14)[1:], q0)
    Q0 = torch.stack([reach.q, reach.q + 0.1, reach.q - 0.1])  # [3, 13, 7]
    fast = TransitCost(kin, q0, T_goal, boxes, held)
    ref = ReferenceCost(kin, q0, T_goal, boxes, held)
    assert torch.allclose(fast(Q0), ref(Q0), rtol=1e-12, atol=0)
    assert all(float(t.sum()) > 0 for t in (fast.terms["clearance"], fast.terms["goal"], fast.terms["smooth"]))
    Q_ref, c_ref = reference_optimize(ref, Q0, iters=40)
    Q_new, c_new = optimize(fast, Q0, iters=40)
    assert bool((c_new <= c_ref * (1 + 1e-9)).all()), (c_new, c_ref)
    assert torch.allclose(Q_new, Q_ref, atol=1e-9, rtol=0)
    assert bool((c_new < 0.5 * fast(Q0)).all()), "and the optimisation did something"


def test_optimising_a_plan_keeps_it_collision_free_and_lowers_its_cost() -> None:
    """Stack wall: from above cube A to above cube B the straight way runs through the wall; OMPL's path goes around,
    and optimising it (the row optimize_init=plan puts first) keeps it clear in MuJoCo's check while the cost falls."""
    pytest.importorskip("ompl")
    from mgtorch.datagen.planning import plan_path

    env = ManipulationEnv(task="stack_wall", variant="D1_wall")
    env.reset(seed=0)
    kin = kinematics(str(env.task.xml_file))
    q_now = env.data.qpos[env.arm_qpos].copy()
    T_a, T_b = env.eef_pose(), env.eef_pose()
    T_a[:3, 3] = env.object_pose("cubeA")[:3, 3] + [0.0, 0.0, 0.06]
    T_b[:3, 3] = env.object_pose("cubeB")[:3, 3] + [0.0, 0.0, 0.06]
    chk = ConfigChecker(env)
    chk.setup(None)
    q_a, q_b = (solve_targets(kin, T[None], q_now).q[0].numpy() for T in (T_a, T_b))
    env.data.qpos[env.arm_qpos] = q_a  # start above A
    mujoco.mj_forward(env.model, env.data)
    chk.setup(None)
    straight = densify(kin, np.linspace(q_a, q_b, 20), MAX_JOINT_STEP / 3, MAX_EEF_STEP / 3)
    assert not chk.path_valid(straight), "the case needs the wall in the way"
    plan = plan_path(chk, q_a, q_b, kin.q_min.numpy(), kin.q_max.numpy(), 5.0)
    n = 30
    Q0 = torch.as_tensor(resample(plan, n))[None]
    assert np.allclose(Q0[0, -1].numpy(), q_b) and chk.path_valid(densify(kin, np.concatenate([q_a[None], Q0[0]]),
                                                                          MAX_JOINT_STEP / 3, MAX_EEF_STEP / 3))
    cost = TransitCost(kinematics(str(env.task.xml_file), analytical_grad=False), torch.as_tensor(q_a),
                       torch.as_tensor(T_b), scene_boxes(chk), held_points(chk))
    c0 = float(cost(Q0)[0])
    Q, c = optimize(cost, Q0)
    assert float(c[0]) < 0.5 * c0, (float(c[0]), c0)
    path = np.concatenate([q_a[None], Q[0].numpy()])
    assert chk.path_valid(densify(kin, path, MAX_JOINT_STEP / 3, MAX_EEF_STEP / 3))
    with torch.no_grad():
        T_end = kin(Q[0, -1])
    assert np.linalg.norm(T_end[:3, 3].numpy() - T_b[:3, 3]) < 0.01
    # optimize_paths puts the plan's row among the linear ones; one of them is this path again
    paths = optimize_paths(kin, chk, q_a, T_a, T_b, plan)
    assert len(paths) == 7 and all(np.allclose(p[0], q_a) for p in paths)


def test_an_unknown_optimize_init_is_refused() -> None:
    with pytest.raises(ConfigError, match="datagen.optimize_init"):
        DatagenConfig(transit="optimize", optimize_init="teleport")
