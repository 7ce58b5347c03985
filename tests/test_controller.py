"""Checks of the operational-space controller (mgtorch/envs/controller.py) against first principles.

Tracking of absolute targets; the delta-action convention (p* = p + a s_p, R* = exp(a s_r) R against the
measured pose, with mgtorch.geometry as the independent reference); the inverse map; config validation; and
that the arm is really torque-driven (no weld to the target, no mocap hand). The rotation-vector maps it uses are
mgtorch.geometry_np's (tests/test_geometry_np.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from mgtorch import geometry as g
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.controller import ControllerConfig
from mgtorch.envs.factory import make_env
from mgtorch.errors import ConfigError

POS_TOL, ROT_TOL = 0.005, 0.05  # m, rad: what the controller promises (controller.py docstring)


@pytest.fixture
def env() -> ManipulationEnv:
    env = make_env("stack", "D0")
    env.reset(seed=0)
    return env


def exp_ref(rv: np.ndarray) -> np.ndarray:
    """exp map [3] -> [3, 3] in float64 through mgtorch.geometry (independent of MuJoCo's quaternion code)."""
    return g.axis_angle_to_matrix(torch.as_tensor(rv, dtype=torch.float64)).numpy()


def rot_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic distance (rad) between two rotations [3, 3]."""
    return float(np.arccos(np.clip((np.trace(R_a.T @ R_b) - 1.0) / 2.0, -1.0, 1.0)))


# --- tracking -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_tracks_absolute_targets(env: ManipulationEnv, seed: int) -> None:
    rng = np.random.default_rng([7, seed])
    env.reset(seed=seed)
    T0 = env.eef_pose()
    dp = rng.normal(size=3)
    dp[2] = abs(dp[2])  # upper half-ball: below the home pose the fingers would meet the table or the cubes
    dp *= rng.uniform(0.05, 0.15) / np.linalg.norm(dp)
    p_t = T0[:3, 3] + dp
    # up to 0.5 rad of yaw and 0.2 rad of tilt: robosuite's home posture lies 0.2 rad from the Panda's wrist
    # singularity (joint6 = pi, joints 5 and 7 aligned), and tilts that cross it are tracked far more slowly
    heading = rng.uniform(0, 2 * np.pi)
    tilt = rng.uniform(0.0, 0.2) * np.array([np.cos(heading), np.sin(heading), 0.0])
    R_t = exp_ref(np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)])) @ exp_ref(tilt) @ T0[:3, :3]
    for _ in range(40):
        env.step_target(p_t, R_t, -1.0)
    T = env.eef_pose()
    assert np.linalg.norm(T[:3, 3] - p_t) < POS_TOL, f"position error {np.linalg.norm(T[:3, 3] - p_t):.4f} m"
    assert rot_angle(T[:3, :3], R_t) < ROT_TOL, f"rotation error {rot_angle(T[:3, :3], R_t):.4f} rad"
    np.testing.assert_allclose(env.last_target, np.block([[R_t, p_t[:, None]], [np.zeros((1, 3)), 1.0]]))


# --- delta actions ------------------------------------------------------------------------------------------
def test_delta_action_semantics(env: ManipulationEnv) -> None:
    """Each step's target is the *measured* pose before the step (not the last target) moved by the action."""
    cfg = env.cfg.controller
    rng = np.random.default_rng(1)
    mid = env.controller.mocap_id
    for _ in range(6):
        a = np.concatenate([rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 1)])
        T = env.eef_pose()
        env.step(a)
        p_ref = T[:3, 3] + a[:3] * cfg.max_dpos
        R_ref = exp_ref(a[3:6] * cfg.max_drot) @ T[:3, :3]
        np.testing.assert_allclose(env.last_target[:3, 3], p_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(env.last_target[:3, :3], R_ref, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(env.last_target[3], [0, 0, 0, 1])
        # the reference frame the C-side law measures against reaches the target when the step is within the
        # rate limit; else it has moved towards it by exactly the limit (see test_reference_rate_limit)
        q = env.data.mocap_quat[mid]  # MuJoCo (w, x, y, z)
        R_mocap = g.quat_to_matrix(torch.tensor([q[1], q[2], q[3], q[0]], dtype=torch.float64)).numpy()
        if rot_angle(R_ref, T[:3, :3]) < 0.5 * cfg.max_ref_rot_speed / env.cfg.control_hz:
            np.testing.assert_allclose(env.data.mocap_pos[mid], p_ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(R_mocap, R_ref, rtol=0, atol=1e-9)


def test_delta_action_is_clipped(env: ManipulationEnv) -> None:
    cfg = env.cfg.controller
    a = np.array([3.0, -2.0, 0.5, 0.0, 4.0, -1.5, 0.0])
    T = env.eef_pose()
    env.step(a)
    a_c = np.clip(a, -1, 1)
    np.testing.assert_allclose(env.last_target[:3, 3], T[:3, 3] + a_c[:3] * cfg.max_dpos, atol=1e-12)
    R_ref = exp_ref(a_c[3:6] * cfg.max_drot) @ T[:3, :3]
    np.testing.assert_allclose(env.last_target[:3, :3], R_ref, atol=1e-12)


def test_target_to_delta_inverts_delta_to_target(env: ManipulationEnv) -> None:
    rng = np.random.default_rng(2)
    ctrl = env.controller
    for _ in range(50):
        a = rng.uniform(-1, 1, 6)
        p_t, R_t = ctrl.delta_to_target(env.data, a)
        np.testing.assert_allclose(ctrl.target_to_delta(env.data, p_t, R_t), a, rtol=0, atol=1e-9)
    # a target beyond one step's reach gives the saturated action pointing at it
    T = env.eef_pose()
    a = ctrl.target_to_delta(env.data, T[:3, 3] + np.array([1.0, 0.0, -1.0]), T[:3, :3])
    np.testing.assert_allclose(a, [1, 0, -1, 0, 0, 0], atol=1e-9)


# --- config -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key,value", [
    ("kp_pos", 0.0), ("kd_pos", -1.0), ("kp_rot", 0.0), ("kd_rot", -3.0), ("max_force", 0.0),
    ("max_torque", -1.0), ("max_dpos", 0.0), ("max_drot", -0.1), ("kp_null", -1.0),
    ("gripper_open", 0.0), ("gripper_open", 0.05),
])
def test_controller_config_validation(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=f"controller.{key}"):
        ControllerConfig(**{key: value})


def test_env_config_validates_nested_controller() -> None:
    with pytest.raises(ConfigError, match="controller.max_dpos"):
        make_env("stack", controller={"max_dpos": -1.0})
    ControllerConfig(kp_null=0.0)  # the null-space term may be switched off


def test_configured_gains_reach_the_model() -> None:
    cfg = ControllerConfig(kp_pos=500.0, kd_pos=40.0, kp_rot=30.0, kd_rot=2.0, max_force=100.0,
                           max_torque=10.0)
    env = make_env("stack", controller=cfg)
    acts = env.controller.arm_acts
    np.testing.assert_array_equal(env.model.actuator_biasprm[acts[:3], 1:3], [[-500.0, -40.0]] * 3)
    np.testing.assert_array_equal(env.model.actuator_biasprm[acts[3:], 1:3], [[-30.0, -2.0]] * 3)
    np.testing.assert_array_equal(env.model.actuator_forcerange[acts[:3]], [[-100.0, 100.0]] * 3)
    np.testing.assert_array_equal(env.model.actuator_forcerange[acts[3:]], [[-10.0, 10.0]] * 3)


# --- torque-driven arm --------------------------------------------------------------------------------------
def _arm_bodies(m: mujoco.MjModel) -> list[int]:
    """Bodies of the arm and hand: link0 and everything below it."""
    root = m.body("link0").id
    out = []
    for b in range(m.nbody):
        a = b
        while a not in (0, root):
            a = m.body_parentid[a]
        if a == root:
            out.append(b)
    return out


def test_arm_is_not_welded_or_mocap(env: ManipulationEnv) -> None:
    m = env.model
    target = m.body("target").id
    assert m.body_mocapid[target] >= 0  # the target frame is the only kinematically moved part of the robot
    arm = _arm_bodies(m)
    assert m.body("hand").id in arm and len(arm) >= 11
    assert all(m.body_mocapid[b] == -1 for b in arm), "an arm body is a mocap body"
    for i in range(m.neq):
        assert m.eq_type[i] != mujoco.mjtEq.mjEQ_WELD, f"equality {i} is a weld"
        if m.eq_type[i] == mujoco.mjtEq.mjEQ_CONNECT:
            assert target not in (m.eq_obj1id[i], m.eq_obj2id[i]), f"equality {i} connects the target body"
    # the arm joints are driven by the Cartesian site actuators, by plain torque motors for the null-space
    # term (gain 1, no bias: no joint position servos) and by the speed guard's dampers (a bias in the joint's
    # speed only: no position term either)
    arm_joints = {m.joint(f"joint{i}").id for i in range(1, 8)}
    guard = set(env.controller.guard_acts.ravel().tolist())
    for act in range(m.nu):
        if m.actuator_trntype[act] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[act, 0] in arm_joints:
            name = m.actuator(act).name
            if act in guard:
                assert m.actuator_gainprm[act, 0] == 0.0 and m.actuator_biasprm[act, 1] == 0.0, f"{name} is a servo"
                continue
            assert act in env.controller.null_acts, f"actuator {name} drives an arm joint"
            assert m.actuator_gainprm[act, 0] == 1.0 and not m.actuator_biasprm[act].any(), f"{name} is a servo"
    assert all(m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE for a in env.controller.arm_acts)


def _move_target_and_wait(env: ManipulationEnv, offset: np.ndarray, steps: int = 40) -> float:
    T0 = env.eef_pose()
    for _ in range(steps):
        env.step_target(T0[:3, 3] + offset, T0[:3, :3], -1.0)
    return float(np.linalg.norm(env.eef_pose()[:3, 3] - T0[:3, 3]))


def test_zero_gains_do_not_track(env: ManipulationEnv) -> None:
    """The target pulls the hand only through the controller's gains: with them zeroed, the hand stays put."""
    offset = np.array([0.08, -0.05, 0.06])
    reference = make_env("stack", "D0")
    reference.reset(seed=0)
    assert _move_target_and_wait(reference, offset) > 0.9 * np.linalg.norm(offset)

    acts = env.controller.arm_acts
    env.model.actuator_biasprm[acts, 1:3] = 0.0  # kp = kd = 0 in the C-side law
    env.cfg.controller.kp_null = 0.0
    env.data.ctrl[env.controller.null_acts] = 0.0
    moved = _move_target_and_wait(env, offset)
    assert moved < 0.01, f"the hand followed a target with zero gains ({moved:.4f} m)"
    np.testing.assert_array_equal(env.data.actuator_force[acts], 0.0)
