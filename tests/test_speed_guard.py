"""The controller's joint speed guard keeps the arm within Franka's joint speed limits (mgtorch/envs/controller.py).

Franka's control stack aborts a motion whose joint speeds pass the datasheet's limits, so the torque law itself has
to stay within them; generation rejects a demo that does not (reject_over_limits). Measured at every physics step,
with the same probe generation uses (mgtorch/datagen/validity.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mgtorch.datagen.validity import SPEED_LIMITS, PhysicalValidity, ValidityProbe
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.controller import JOINT_SPEED_LIMITS, ControllerConfig
from mgtorch.envs.factory import make_env
from mgtorch.errors import ConfigError
from mgtorch.geometry_np import axis_angle_to_matrix

LIMITS = np.array(JOINT_SPEED_LIMITS)


def _env(guard: bool) -> ManipulationEnv:
    env = make_env("stack", "D0", controller=ControllerConfig(speed_guard=guard))
    env.reset(seed=0)
    return env


def _speed_ratios_holding(env: ManipulationEnv, joint: int, ratio: float, control_steps: int = 1) -> np.ndarray:
    """|qdot| / limit [physics steps, 7] at the start of each physics step while the controller holds the hand
    where it is, from the current state with arm joint `joint` (0-based) set moving at `ratio` times its limit."""
    m, d = env.model, env.data
    d.qvel[env.arm_dofs[joint]] = ratio * LIMITS[joint]
    mujoco.mj_forward(m, d)
    ratios: list[np.ndarray] = []

    class Look:
        def run_steps(self, n: int) -> None:
            for _ in range(n):
                ratios.append(np.abs(d.qvel[env.arm_dofs]) / LIMITS)
                mujoco.mj_step(m, d)

    p, R = env.controller.eef_pose(d)
    env.monitor = Look()
    try:
        for _ in range(control_steps):
            env.act_target(p, R, -1.0)
    finally:
        env.monitor = None
    return np.array(ratios)


def test_the_guard_holds_to_the_limits_generation_checks() -> None:
    """The guard's speed limits are Franka's datasheet values, those the validity probe measures against."""
    assert tuple(SPEED_LIMITS) == (2.175,) * 4 + (2.61,) * 3 == JOINT_SPEED_LIMITS


@pytest.mark.parametrize("joint", [0, 3, 6])
def test_a_joint_past_its_speed_limit_is_slowed_below_it_within_a_few_physics_steps(joint: int) -> None:
    """A hand-built state with a joint at 1.2x its speed limit: the controller alone (holding the hand still) has
    every joint below its limit after at most 5 physics steps (10 ms), and keeps it there."""
    r = _speed_ratios_holding(_env(True), joint, 1.2)
    assert r[0, joint] == pytest.approx(1.2)
    assert r[5:].max() < 1.0, f"still {r[5:].max(axis=0).round(2)} of the limits after 5 physics steps"
    # the guard holds a margin below the limit: it engages at speed_guard_onset
    assert r[10:].max() < ControllerConfig().speed_guard_onset + 0.05


def test_without_the_guard_a_fast_base_joint_stays_over_its_limit() -> None:
    """The same start with the guard off: the Cartesian law's damping alone leaves joint 1 over its limit for
    more than 10 physics steps (which is what the test above would not notice if the guard did nothing)."""
    r = _speed_ratios_holding(_env(False), 0, 1.2)
    assert r[10, 0] > 1.0


def _fast_transit(guard: bool) -> PhysicalValidity:
    """A MimicGen-like transit: the target jumps 0.42 m (out and sideways) and turns the hand 2.5 rad about its
    axis in one control step, then holds; every physics step measured by generation's probe."""
    env = _env(guard)
    probe = ValidityProbe(env)
    env.monitor = probe
    p, R = env.controller.eef_pose(env.data)
    p_target = p + np.array([0.3, -0.3, 0.0])
    R_target = axis_angle_to_matrix(np.array([0.0, 0.0, 2.5])) @ R
    try:
        for _ in range(30):
            env.act_target(p_target, R_target, -1.0)
    finally:
        env.monitor = None
    assert np.linalg.norm(env.controller.eef_pose(env.data)[0] - p_target) < 0.03, "the hand did not get there"
    return probe.result()


def test_guard_keeps_a_fast_transit_within_the_speed_and_torque_limits() -> None:
    on = _fast_transit(True)
    assert on.speed.over_any == 0, f"speed ratios {np.round(on.speed.max_per_joint, 2)}"
    assert max(on.speed.max_per_joint) < 0.95
    assert on.torque.over_any == 0 and max(on.torque.max_per_joint) <= 1.0 + 1e-9
    assert on.limits_exceeded() == []


def test_without_the_guard_the_same_transit_exceeds_the_speed_limits() -> None:
    off = _fast_transit(False)
    assert off.speed.over_any > 0 and max(off.speed.max_per_joint) > 1.5
    assert off.limits_exceeded() == ["speed"]


def test_guard_changes_nothing_below_its_onset() -> None:
    """A motion that never reaches the onset is the same bit for bit with the guard on and off: the guard's
    torque is zero there and MuJoCo's implicit integrator does not see its slope while it is clipped to zero."""
    states = []
    for guard in (True, False):
        env = _env(guard)
        probe = ValidityProbe(env)
        env.monitor = probe
        p, R = env.controller.eef_pose(env.data)
        run = []
        for _ in range(20):
            env.act_target(p + np.array([0.05, -0.03, 0.02]), axis_angle_to_matrix(np.array([0.0, 0.0, 0.3])) @ R,
                           -1.0)
            run.append(env.get_state())
        env.monitor = None
        assert max(probe.result().speed.max_per_joint) < 0.8 * ControllerConfig().speed_guard_onset
        states.append(np.array(run))
    np.testing.assert_array_equal(states[0], states[1])


def test_guard_is_written_into_the_model() -> None:
    """The guard's actuators: a zero torque with the guard off; with it on, -k (qdot - v0) above the onset v0."""
    off, on = _env(False), _env(True)
    c = on.cfg.controller
    for (pos, neg), v_max in zip(on.controller.guard_acts, LIMITS, strict=True):
        assert not off.model.actuator_biasprm[[pos, neg]].any()
        v0 = c.speed_guard_onset * v_max
        b0, b1, b2 = on.model.actuator_biasprm[pos, :3]
        assert b1 == 0.0 and b2 < 0 and b0 == pytest.approx(-b2 * v0), "the guard must be a pure speed damper"
        np.testing.assert_array_equal(on.model.actuator_biasprm[neg, :3], [-b0, 0.0, b2])
        assert on.model.actuator_forcerange[pos][1] == 0.0 and on.model.actuator_forcerange[neg][0] == 0.0


@pytest.mark.parametrize("key,value", [("speed_guard_onset", 0.0), ("speed_guard_onset", 1.0),
                                       ("speed_guard_gain", 0.0)])
def test_guard_config_validation(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=key):
        ControllerConfig(**{key: value})
