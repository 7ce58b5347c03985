"""DMP layer: reproduction, goal adaptation (static and moving), SO(3), batching, gradients, config."""

import math

import pytest
import torch

from mgtorch import geometry
from mgtorch.adapt.dmp import DMPConfig, OrientationDMP, PoseDMP, PositionDMP
from mgtorch.errors import ConfigError

T, DT = 100, 0.05


def _min_jerk_with_bump(start: torch.Tensor, end: torch.Tensor, bump: torch.Tensor) -> torch.Tensor:
    """[T, D]: min-jerk from start to end plus bump * sin^2(pi s)."""
    s = torch.linspace(0.0, 1.0, T, dtype=start.dtype)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    return start + mj[:, None] * (end - start) + torch.sin(math.pi * s)[:, None] ** 2 * bump


def _position_demo(batch: int = 1) -> torch.Tensor:
    """[B, T, 3]: 0.3 m reaches that lift by 5 cm on the way; segment b is shifted and rotated about z."""
    demos = []
    for b in range(batch):
        start = torch.tensor([0.4 + 0.05 * b, -0.1, 0.3])
        end = start + torch.tensor([0.2 * math.cos(0.6 + b), 0.2 * math.sin(0.6 + b), -0.2])  # 0.28 m
        demos.append(_min_jerk_with_bump(start, end, torch.tensor([0.0, 0.0, 0.05 + 0.01 * b])))
    return torch.stack(demos)


def _quat_demo() -> torch.Tensor:
    """[1, T, 4]: a ~86 degree rotation with a 0.3 rad detour about x."""
    rv = _min_jerk_with_bump(
        torch.tensor([0.1, 0.2, -0.3]), torch.tensor([0.8, -0.4, 0.9]), torch.tensor([0.3, 0, 0])
    )
    return geometry.axis_angle_to_quat(rv)[None]


_angle = geometry.rotation_angle_quat


def test_fit_reproduces_demo():
    y = _position_demo()
    dmp = PositionDMP(1, 3)
    dmp.fit(y, DT)
    err = (dmp.rollout(y[:, 0], y[:, -1], T, DT) - y).norm(dim=-1).max().item()
    print(f"position reproduction max error {err * 1e3:.3f} mm")
    assert err < 2e-3
    assert dmp.tau.item() == pytest.approx((T - 1) * DT)


def test_moved_goal_converges_and_keeps_shape():
    y = _position_demo()
    dmp = PositionDMP(1, 3)
    dmp.fit(y, DT)
    # Start and goal shifted alike: the whole motion translates.
    shift = torch.tensor([[0.1, 0.05, -0.02]])
    out = dmp.rollout(y[:, 0] + shift, y[:, -1] + shift, T, DT)
    assert (out - y - shift).norm(dim=-1).max() < 2e-3
    # Goal moved alone: per-dimension scaling of the demo about the start, converging to the new goal.
    goal = y[:, -1] + torch.tensor([[0.05, -0.04, 0.03]])
    out = dmp.rollout(y[:, 0], goal, T + T // 2, DT)
    final = (out[:, -1] - goal).norm().item()
    print(f"moved goal final error {final * 1e3:.4f} mm")
    assert final < 1e-3
    k = (goal - y[:, 0]) / (y[:, -1] - y[:, 0])
    assert (out[:, :T] - (y[:, 0:1] + k[:, None] * (y - y[:, 0:1]))).norm(dim=-1).max() < 3e-3


def test_flat_dimension_is_not_scaled():
    y = _position_demo()
    y[..., 2] = 0.3 + 0.05 * torch.sin(math.pi * torch.linspace(0, 1, T)) ** 2  # z returns to its start
    dmp = PositionDMP(1, 3)
    dmp.fit(y, DT)
    assert dmp.scaled.tolist() == [[True, True, False]]
    assert (dmp.rollout(y[:, 0], y[:, -1], T, DT) - y).norm(dim=-1).max() < 2e-3
    goal = y[:, -1] + torch.tensor([[0.0, 0.0, 0.05]])
    out = dmp.rollout(y[:, 0], goal, T + T // 2, DT)
    assert (out[:, -1] - goal).norm() < 1e-3
    assert out[..., 2].max() < 0.3 + 0.05 + 0.06  # the lift keeps its demonstrated size


def test_goal_changing_mid_rollout_with_step_api():
    y = _position_demo()
    dmp = PositionDMP(1, 3)
    dmp.fit(y, DT)
    state = dmp.init_state(y[:, 0])
    goal = y[:, -1].clone()
    path = [state.y]
    for k in range(2 * T):
        if T // 4 <= k < T // 2:  # the object drifts 2.5 mm per tick for a quarter of the motion
            goal = goal + torch.tensor([[0.0025, 0.001, 0.0]])
        state = dmp.step(state, goal, DT)
        path.append(state.y)
    path = torch.cat(path)
    final = (state.y - goal).norm().item()
    print(f"moving goal final error {final * 1e3:.4f} mm")
    assert final < 1e-3
    assert (path[1:] - path[:-1]).norm(dim=-1).max() < 0.02  # no jumps
    # The rollout's goal_fn form gives the same path.
    goals = [
        y[:, -1] + torch.tensor([[0.0025, 0.001, 0.0]]) * min(max(k - T // 4 + 1, 0), T // 4)
        for k in range(2 * T)
    ]
    out = dmp.rollout(y[:, 0], lambda k, y_now, t: goals[k], 2 * T + 1, DT)
    torch.testing.assert_close(out[0], path)


def test_orientation_reproduces_and_adapts():
    q = _quat_demo()
    dmp = OrientationDMP(1)
    dmp.fit(q, DT)
    err = _angle(dmp.rollout(q[:, 0], q[:, -1], T, DT), q).max().item()
    print(f"orientation reproduction max error {math.degrees(err):.4f} deg")
    assert err < math.radians(0.5)
    goal = geometry.quat_multiply(geometry.axis_angle_to_quat(torch.tensor([[0.0, 0.35, 0.1]])), q[:, -1])
    out = dmp.rollout(q[:, 0], goal, T + T // 2, DT)
    final = _angle(out[:, -1], goal).item()
    print(f"orientation moved goal final error {math.degrees(final):.5f} deg")
    assert final < math.radians(0.05)
    torch.testing.assert_close(out.norm(dim=-1), torch.ones(1, T + T // 2))


def test_batched_fit_equals_separate_fits():
    y = _position_demo(batch=3)
    together = PositionDMP(3, 3)
    together.fit(y, DT)
    out = together.rollout(y[:, 0], y[:, -1], T, DT)
    for b in range(3):
        alone = PositionDMP(1, 3)
        alone.fit(y[b : b + 1], DT)
        torch.testing.assert_close(together.w[b : b + 1], alone.w)
        torch.testing.assert_close(out[b : b + 1], alone.rollout(y[b : b + 1, 0], y[b : b + 1, -1], T, DT))


def test_gradcheck_position_rollout():
    torch.manual_seed(0)
    dmp = PositionDMP(2, 2, DMPConfig(num_basis=5)).double()
    with torch.no_grad():
        dmp.w.normal_()
    y0 = torch.randn(2, 2, dtype=torch.float64, requires_grad=True)
    goal = (y0.detach() + 0.5 + torch.rand(2, 2, dtype=torch.float64)).requires_grad_()
    # dmp.w is passed as an input: gradcheck perturbs it in place, so the module sees every perturbation.
    assert torch.autograd.gradcheck(lambda w, y0, goal: dmp(y0, goal, 6, 0.1, tau=0.8), (dmp.w, y0, goal))


def test_gradcheck_orientation_rollout():
    torch.manual_seed(1)
    dmp = OrientationDMP(1, DMPConfig(num_basis=4)).double()
    with torch.no_grad():
        dmp.w.normal_()
    q0 = geometry.axis_angle_to_quat(torch.tensor([[0.2, -0.1, 0.3]], dtype=torch.float64))
    goal = geometry.axis_angle_to_quat(torch.tensor([[0.9, 0.4, -0.2]], dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(lambda w, goal: dmp(q0, goal, 5, 0.1, tau=0.5), (dmp.w, goal))


def test_fit_gradient_does_not_increase_error():
    y = _position_demo()
    dmp = PositionDMP(1, 3)
    dmp.fit(y, DT)
    closed = (dmp.rollout(y[:, 0], y[:, -1], T, DT) - y).pow(2).sum(-1).mean().item()
    losses = dmp.fit_gradient(y, DT, steps=15, lr=1.0)
    refined = (dmp.rollout(y[:, 0], y[:, -1], T, DT) - y).pow(2).sum(-1).mean().item()
    print(
        f"rms error closed form {math.sqrt(closed) * 1e3:.4f} mm, refined {math.sqrt(refined) * 1e3:.4f} mm"
    )
    assert losses[0] == pytest.approx(closed, rel=1e-4)
    assert refined <= closed
    assert refined == pytest.approx(min(losses), rel=1e-4)


def test_orientation_error_is_the_log_of_the_relative_rotation():
    torch.manual_seed(2)
    a = geometry.axis_angle_to_quat(torch.randn(64, 3, dtype=torch.float64))
    b = geometry.axis_angle_to_quat(torch.randn(64, 3, dtype=torch.float64))
    err = OrientationDMP(64).double()._error(a, b)
    R = geometry.quat_to_matrix(a) @ geometry.quat_to_matrix(b).transpose(-1, -2)
    torch.testing.assert_close(geometry.axis_angle_to_matrix(err), R)  # exp(err) b = a
    assert (err.norm(dim=-1) <= math.pi + 1e-12).all()  # the shortest arc
    torch.testing.assert_close(OrientationDMP(64).double()._error(-a, b), err)  # q and -q are one rotation


def test_pose_dmp_with_4x4_poses():
    poses = geometry.pose_from_pos_quat(_position_demo(), _quat_demo())  # [1, T, 4, 4]
    pos, quat = geometry.pose_to_pos_quat(poses)
    dmp = PoseDMP(1)
    dmp.fit(pos, quat, DT)
    out_p, out_q = dmp.rollout(pos[:, 0], quat[:, 0], (pos[:, -1], quat[:, -1]), T, DT)
    assert out_p.shape == (1, T, 3) and out_q.shape == (1, T, 4)
    out = geometry.pose_from_pos_quat(out_p, out_q)
    assert (out[..., :3, 3] - poses[..., :3, 3]).norm(dim=-1).max() < 2e-3
    assert geometry.rotation_angle(out[..., :3, :3], poses[..., :3, :3]).max() < math.radians(0.5)
    state = dmp.init_state(pos[:, 0], quat[:, 0])
    state = dmp.step(state, pos[:, -1], quat[:, -1], DT)
    torch.testing.assert_close(state.position.y, out_p[:, 1])
    torch.testing.assert_close(state.orientation.y, out_q[:, 1])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("num_basis", 1),
        ("num_basis", 2.5),
        ("alpha", 0.0),
        ("alpha_x", -1.0),
        ("scale_eps", -1e-3),
        ("reg", math.nan),
    ],
)
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ConfigError, match=f"DMPConfig.{field}"):
        DMPConfig(**{field: value})
    assert issubclass(ConfigError, ValueError)


def test_fit_rejects_wrong_batch():
    with pytest.raises(ValueError, match="batch size"):
        PositionDMP(2, 3).fit(_position_demo(batch=1), DT)


def test_orientation_error_gradient_is_finite_at_a_half_turn():
    q = torch.tensor([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    OrientationDMP(2).double()._error(q, torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2, dtype=torch.float64)).sum().backward()
    assert torch.isfinite(q.grad).all()


def test_step_with_held_goal_scales_is_identical():
    pos, quat = _position_demo(), _quat_demo()
    dmp = PoseDMP(1).double()
    dmp.fit(pos.double(), quat.double(), DT)
    g_p, g_q = pos[:, -1].double() + 0.03, quat[:, -1].double()
    a = b = dmp.init_state(pos[:, 0].double(), quat[:, 0].double())
    scales = (dmp.position.goal_scale(g_p, a.position.y0), dmp.orientation.goal_scale(g_q, a.orientation.y0))
    for _ in range(20):
        a = dmp.step(a, g_p, g_q, DT)
        b = dmp.step(b, g_p, g_q, DT, scales=scales)
    torch.testing.assert_close(a.position.y, b.position.y, rtol=0, atol=0)
    torch.testing.assert_close(a.orientation.y, b.orientation.y, rtol=0, atol=0)
