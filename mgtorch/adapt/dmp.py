"""Dynamic movement primitives over end-effector poses: batched, differentiable, steppable tick by tick.

DynaMimicGen fits one DMP per subtask segment of a source demonstration and, while generating, steps it once
per control tick toward a goal re-derived from the object's *current* pose, so the motion bends when the
object moves. This module is the DMP layer only; the generator owns goals, grippers and abort checks.

Transformation and canonical systems (Ijspeert et al. 2013, the form of the DynaMimicGen paper)::

    tau^2 y'' = alpha (beta (g - y) - tau y') + f(x),      beta = alpha / 4 (critically damped)
    tau x'    = -alpha_x x,                                 x(0) = 1
    f(x)      = x * s(g, y0) * sum_i psi_i(x) w_i / sum_i psi_i(x)
    psi_i(x)  = exp(-h_i (x - c_i)^2),   c = exp(-alpha_x linspace(0, 1, N)),   h_i = 1 / (c_{i+1} - c_i)^2

tau is the segment's duration (the demonstrated one unless overridden), so x(tau) = exp(-alpha_x): the
default alpha_x = ln(100) makes the phase decay to 0.01 at the demonstrated end, and the centres are equally
spaced in time. The forcing is switched off once t > tau; from then on the DMP is a critically damped spring
toward the (possibly still moving) goal, instead of carrying on with the demo's last acceleration.

Goal scaling s(g, y0), per dimension: s = g - y0 where the *demonstrated* displacement |g_demo - y0_demo|
exceeds ``config.scale_eps``, else s = 1 (that dimension's forcing is kept in absolute units). Dividing the
target forcing by a near-zero demonstrated displacement would blow the weights up and make the shape explode
at any new goal. The mask is decided once by ``fit`` and stored in the buffer ``scaled``, so fit and rollout
always agree.

Discretisation: semi-implicit Euler, yd_{k+1} = yd_k + dt ydd_k and y_{k+1} = y_k + dt yd_{k+1}; the phase
is integrated exactly, x_{k+1} = x_k exp(-alpha_x dt / tau). ``fit`` takes the demo's velocities and
accelerations from the finite differences that invert this integrator (backward differences for yd, the
central second difference for ydd), so an exact regression would reproduce the demo sample for sample at
the demo's dt.

Orientation (Ude et al. 2014), quaternions (x, y, z, w), angular velocity omega in the world frame::

    tau^2 omega' = alpha (beta 2 log(g * q^-1) - tau omega) + f(x),     s(g, q0) = 2 log(g * q0^-1)
    q_{k+1}      = exp(dt / 2 * omega_{k+1}) * q_k

which is Ude's tau eta' = alpha (beta 2 log(g * q^-1) - eta) + f, tau q' = eta * q / 2 with eta = tau omega.
2 log(q) is the rotation vector of q (shortest arc), exp(v) = (sin|v| v/|v|, cos|v|).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor, nn

from mgtorch.errors import ConfigError
from mgtorch.geometry import axis_angle_to_quat, quat_conjugate, quat_multiply, quat_to_axis_angle

GoalFn = Callable[[int, Tensor, float], Tensor]


@dataclass
class DMPConfig:
    """Hyper-parameters shared by the position and orientation DMPs.

    num_basis: basis functions per dimension (the public DynaMimicGen code's N).
    alpha: spring-damper gain; beta = alpha / 4 gives critical damping.
    alpha_x: phase decay; x(tau) = exp(-alpha_x), so ln(100) leaves x = 0.01 at the demonstrated end.
    scale_eps: demonstrated displacements |g - y0| at or below this (m, or rad for orientation) do not
        scale the forcing (see the module docstring).
    reg: ridge term added to each locally weighted regression's denominator.
    """

    num_basis: int = 100
    alpha: float = 25.0
    alpha_x: float = math.log(100.0)
    scale_eps: float = 1e-3
    reg: float = 1e-10

    def __post_init__(self) -> None:
        if isinstance(self.num_basis, bool) or not isinstance(self.num_basis, int) or self.num_basis < 2:
            raise ConfigError(f"DMPConfig.num_basis must be an integer >= 2, got {self.num_basis!r}")
        for name in ("alpha", "alpha_x"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"DMPConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("scale_eps", "reg"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"DMPConfig.{name} must be a finite number >= 0, got {value!r}")

    @property
    def beta(self) -> float:
        return self.alpha / 4.0


class DMPState(NamedTuple):
    """Integrator state of a batch of DMPs; y0 is kept because the forcing's goal scaling needs the start.

    y: [B, D] position, or [B, 4] quaternion (x, y, z, w) for orientation.
    yd: [B, D] velocity (world-frame angular velocity [B, 3] for orientation).
    x: [B] phase, 1 at the start.
    y0: like y, the start of the movement.
    """

    y: Tensor
    yd: Tensor
    x: Tensor
    y0: Tensor


class _DMP(nn.Module):
    """Shared canonical system, basis, regression and integrator; subclasses give the manifold's
    ``_error(a, b)`` (a minus b in the tangent space, [..., D]) and ``_integrate(y, v, dt)``."""

    w: nn.Parameter
    tau: Tensor
    scaled: Tensor

    def __init__(self, batch_size: int, dim: int, config: DMPConfig | None = None) -> None:
        super().__init__()
        if batch_size < 1 or dim < 1:
            raise ValueError(f"batch_size and dim must be >= 1, got {batch_size} and {dim}")
        self.config = config if config is not None else DMPConfig()
        self.batch_size, self.dim = batch_size, dim
        n = self.config.num_basis
        centres = torch.exp(-self.config.alpha_x * torch.linspace(0.0, 1.0, n))
        dc = centres[1:] - centres[:-1]
        widths = 1.0 / torch.cat([dc, dc[-1:]]) ** 2
        self.register_buffer("centres", centres)
        self.register_buffer("widths", widths)
        self.w = nn.Parameter(torch.zeros(batch_size, dim, n))
        self.register_buffer("tau", torch.ones(batch_size))
        self.register_buffer("scaled", torch.ones(batch_size, dim, dtype=torch.bool))

    # --- manifold hooks -------------------------------------------------------------------------------------
    def _error(self, a: Tensor, b: Tensor) -> Tensor:
        raise NotImplementedError

    def _integrate(self, y: Tensor, v: Tensor, dt: float) -> Tensor:
        raise NotImplementedError

    # --- pieces ---------------------------------------------------------------------------------------------
    def basis(self, x: Tensor) -> Tensor:
        """Normalised basis psi_i(x) / sum_j psi_j(x), x: [...] -> [..., N]. A softmax of the log-basis, so it
        never divides 0 by 0 when every psi underflows (x well past the last centre)."""
        return torch.softmax(-self.widths * (x.unsqueeze(-1) - self.centres) ** 2, dim=-1)

    def goal_scale(self, goal: Tensor, y0: Tensor) -> Tensor:
        """s(g, y0) [B, D]: the displacement where the fit scaled by it, 1 elsewhere."""
        err = self._error(goal, y0)
        return torch.where(self.scaled, err, torch.ones_like(err))

    def forcing(self, x: Tensor, scale: Tensor) -> Tensor:
        """f(x) [B, D] for phase x [B] and goal scale [B, D]; zero once the phase has passed its end."""
        weighted = torch.einsum("bn,bdn->bd", self.basis(x), self.w)
        # The last weights carry the demo's final acceleration amplified by 1 / x(tau); left on, they would
        # push y past the goal after tau. The relative margin only absorbs rounding of x at the last tick.
        active = x > math.exp(-self.config.alpha_x) * (1.0 + 1e-4)
        return torch.where(active, x, torch.zeros_like(x)).unsqueeze(-1) * scale * weighted

    def _tau(self, tau: float | Tensor | None, ref: Tensor) -> Tensor:
        if tau is None:
            tau = self.tau
        return torch.as_tensor(tau, dtype=ref.dtype, device=ref.device).expand(self.batch_size)

    # --- integration ----------------------------------------------------------------------------------------
    def init_state(self, y0: Tensor, yd0: Tensor | None = None) -> DMPState:
        """State at rest (or with velocity yd0 [B, D]) at y0, phase 1."""
        yd = torch.zeros(*y0.shape[:-1], self.dim, dtype=y0.dtype, device=y0.device) if yd0 is None else yd0
        return DMPState(y0, yd, torch.ones(y0.shape[:-1], dtype=y0.dtype, device=y0.device), y0)

    def step(self, state: DMPState, goal: Tensor, dt: float, tau: float | Tensor | None = None,
             scale: Tensor | None = None) -> DMPState:
        """One tick of length dt toward goal (like state.y); the goal may differ on every call.

        scale: ``goal_scale(goal, state.y0)`` when the caller already has it (a goal fixed for the rollout)."""
        cfg = self.config
        tau_b = self._tau(tau, state.x)
        tau_c = tau_b.unsqueeze(-1)
        f = self.forcing(state.x, self.goal_scale(goal, state.y0) if scale is None else scale)
        ydd = (cfg.alpha * (cfg.beta * self._error(goal, state.y) - tau_c * state.yd) + f) / tau_c**2
        yd = state.yd + dt * ydd
        y = self._integrate(state.y, yd, dt)
        x = state.x * torch.exp(-cfg.alpha_x * dt / tau_b)
        return DMPState(y, yd, x, state.y0)

    def rollout(
        self,
        y0: Tensor,
        goal: Tensor | GoalFn,
        num_steps: int,
        dt: float,
        tau: float | Tensor | None = None,
        yd0: Tensor | None = None,
    ) -> Tensor:
        """Integrate from y0 [B, Y]; returns [B, num_steps, Y], sample 0 being y0.

        goal: [B, Y], or goal_fn(step, y, t) -> [B, Y] called every tick with the current y and t = step * dt.
        tau: [B] or scalar duration, default the fitted one. yd0: [B, D] start velocity, default 0.
        Differentiable wrt w, y0, the goal and tau.
        """
        state = self.init_state(y0, yd0)
        ys = [y0]
        for k in range(num_steps - 1):
            g = goal(k, state.y, k * dt) if callable(goal) else goal
            state = self.step(state, g, dt, tau)
            ys.append(state.y)
        return torch.stack(ys, dim=1)

    forward = rollout

    # --- learning -------------------------------------------------------------------------------------------
    def _check_demo(self, y_demo: Tensor) -> None:
        if y_demo.dim() != 3 or y_demo.shape[0] != self.batch_size or y_demo.shape[1] < 3:
            raise ValueError(
                f"y_demo must be [B={self.batch_size}, T>=3, Y], got {tuple(y_demo.shape)}; "
                "build the DMP with the demo's batch size"
            )

    @torch.no_grad()
    def fit(self, y_demo: Tensor, dt: float, yd0: Tensor | None = None) -> None:
        """Closed-form fit by locally weighted regression (Schaal), all segments at once.

        y_demo: [B, T, Y] samples dt apart; yd0: [B, D] start velocity (zeros, as ``rollout`` assumes).
        Sets w, tau = (T - 1) dt and the goal-scaling mask.
        """
        self._check_demo(y_demo)
        cfg = self.config
        y_demo = y_demo.to(self.w.dtype)
        t = y_demo.shape[1]
        y0, g = y_demo[:, 0], y_demo[:, -1]
        tau = (t - 1) * dt
        v = self._error(y_demo[:, 1:], y_demo[:, :-1]) / dt  # v_1 .. v_{T-1}
        v0 = torch.zeros_like(v[:, 0]) if yd0 is None else yd0.to(v.dtype)
        v = torch.cat([v0.unsqueeze(1), v], dim=1)  # [B, T, D]
        acc = (v[:, 1:] - v[:, :-1]) / dt  # what step k must produce, k = 0 .. T-2
        err = self._error(g.unsqueeze(1), y_demo[:, :-1])
        f_target = tau**2 * acc - cfg.alpha * (cfg.beta * err - tau * v[:, :-1])  # [B, T-1, D]

        disp = self._error(g, y0)
        self.scaled.copy_(disp.abs() > cfg.scale_eps)
        self.tau.fill_(tau)
        scale = self.goal_scale(g, y0)  # [B, D]

        x = torch.exp(-cfg.alpha_x * torch.arange(t - 1, dtype=y_demo.dtype, device=y_demo.device) / (t - 1))
        # LWR per basis i: min_w sum_t psi_i(x_t) (f_t - w x_t s)^2. Each basis' weights are rescaled to peak
        # at 1, which leaves its solution unchanged but keeps the denominator away from underflow.
        log_psi = -self.widths * (x.unsqueeze(-1) - self.centres) ** 2  # [T-1, N]
        psi = torch.exp(log_psi - log_psi.max(dim=0, keepdim=True).values)
        num = torch.einsum("tn,t,btd->bdn", psi, x, f_target)
        den = torch.einsum("tn,t->n", psi, x**2) + cfg.reg
        self.w.copy_(num / (den * scale.unsqueeze(-1)))

    def fit_gradient(
        self,
        y_demo: Tensor,
        dt: float,
        steps: int = 100,
        lr: float = 1.0,
        yd0: Tensor | None = None,
        init: bool = True,
    ) -> list[float]:
        """Refine w by Adam through the rollout, minimising the mean squared error to y_demo [B, T, Y].

        init: start from the closed-form ``fit`` (which also sets tau and the scaling mask). The best weights
        seen are kept, so the error never ends above where it started. Returns the loss of every step.
        """
        self._check_demo(y_demo)
        if init:
            self.fit(y_demo, dt, yd0)
        y_demo = y_demo.detach().to(self.w.dtype)
        opt = torch.optim.Adam([self.w], lr=lr)
        best, best_w, losses = math.inf, self.w.detach().clone(), []
        for _ in range(steps + 1):
            opt.zero_grad()
            y = self.rollout(y_demo[:, 0], y_demo[:, -1], y_demo.shape[1], dt, yd0=yd0)
            loss = self._error(y_demo, y).pow(2).sum(-1).mean()
            losses.append(loss.item())
            if losses[-1] < best:
                best, best_w = losses[-1], self.w.detach().clone()
            loss.backward()
            opt.step()
        with torch.no_grad():
            self.w.copy_(best_w)
        return losses


class PositionDMP(_DMP):
    """B independent D-dimensional DMPs (one per segment); y: [B, D]."""

    def _error(self, a: Tensor, b: Tensor) -> Tensor:
        return a - b

    def _integrate(self, y: Tensor, v: Tensor, dt: float) -> Tensor:
        return y + dt * v


class OrientationDMP(_DMP):
    """B orientation DMPs on SO(3) (Ude et al. 2014); y: quaternions [B, 4] (x, y, z, w), omega [B, 3]."""

    def __init__(self, batch_size: int, config: DMPConfig | None = None) -> None:
        super().__init__(batch_size, 3, config)

    def _error(self, a: Tensor, b: Tensor) -> Tensor:
        return quat_to_axis_angle(quat_multiply(a, quat_conjugate(b)))  # shortest arc; finite gradients at pi

    def _integrate(self, y: Tensor, v: Tensor, dt: float) -> Tensor:
        q = quat_multiply(axis_angle_to_quat(dt * v), y)
        return q / q.norm(dim=-1, keepdim=True)


class PoseDMPState(NamedTuple):
    """Position state (y [B, 3]) and orientation state (y [B, 4] quaternion, yd [B, 3] omega)."""

    position: DMPState
    orientation: DMPState


PoseGoalFn = Callable[[int, Tensor, Tensor, float], tuple[Tensor, Tensor]]


class PoseDMP(nn.Module):
    """End-effector pose DMP: a 3-D PositionDMP and an OrientationDMP sharing phase timing.

    Positions are [B, T, 3] (per tick [B, 3]), quaternions [B, T, 4] (x, y, z, w); convert 4x4 poses with
    ``mgtorch.geometry.pose_to_pos_quat`` and back with ``mgtorch.geometry.pose_from_pos_quat``.
    """

    def __init__(self, batch_size: int, config: DMPConfig | None = None) -> None:
        super().__init__()
        self.position = PositionDMP(batch_size, 3, config)
        self.orientation = OrientationDMP(batch_size, config)

    def fit(self, pos: Tensor, quat: Tensor, dt: float) -> None:
        """Closed-form fit to positions [B, T, 3] and quaternions [B, T, 4] sampled dt apart."""
        self.position.fit(pos, dt)
        self.orientation.fit(quat, dt)

    def fit_gradient(
        self, pos: Tensor, quat: Tensor, dt: float, steps: int = 100, lr: float = 1.0
    ) -> tuple[list[float], list[float]]:
        """Closed-form fit, then Adam refinement of each part; returns both loss histories."""
        return (
            self.position.fit_gradient(pos, dt, steps, lr),
            self.orientation.fit_gradient(quat, dt, steps, lr),
        )

    def init_state(self, pos0: Tensor, quat0: Tensor) -> PoseDMPState:
        return PoseDMPState(self.position.init_state(pos0), self.orientation.init_state(quat0))

    def step(
        self,
        state: PoseDMPState,
        goal_pos: Tensor,
        goal_quat: Tensor,
        dt: float,
        tau: float | Tensor | None = None,
        scales: tuple[Tensor, Tensor] | None = None,
    ) -> PoseDMPState:
        """One tick toward goal_pos [B, 3], goal_quat [B, 4] (re-derive them from the object every tick).

        scales: the position and orientation goal scales, when the caller holds them for a fixed goal."""
        pos_scale, rot_scale = (None, None) if scales is None else scales
        return PoseDMPState(
            self.position.step(state.position, goal_pos, dt, tau, pos_scale),
            self.orientation.step(state.orientation, goal_quat, dt, tau, rot_scale),
        )

    def rollout(
        self,
        pos0: Tensor,
        quat0: Tensor,
        goal: tuple[Tensor, Tensor] | PoseGoalFn,
        num_steps: int,
        dt: float,
        tau: float | Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Positions [B, num_steps, 3] and quaternions [B, num_steps, 4] from (pos0 [B, 3], quat0 [B, 4]).

        goal: (pos [B, 3], quat [B, 4]), or goal_fn(step, pos, quat, t) -> (pos, quat) called every tick.
        """
        state = self.init_state(pos0, quat0)
        ps, qs = [pos0], [quat0]
        for k in range(num_steps - 1):
            gp, gq = goal(k, state.position.y, state.orientation.y, k * dt) if callable(goal) else goal
            state = self.step(state, gp, gq, dt, tau)
            ps.append(state.position.y)
            qs.append(state.orientation.y)
        return torch.stack(ps, dim=1), torch.stack(qs, dim=1)

    forward = rollout
