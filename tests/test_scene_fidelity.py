"""The scene against the benchmark's (robosuite / MimicGen, ../shared TASKS.md) and the robot against Franka's limits.

Dimensions are read back from the compiled MuJoCo model; reset distributions are checked over 200 resets against
the published ranges (inside them, and spread over them); joint torques are checked at every physics step.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mgtorch.envs.base import ARM_JOINTS, Q_HOME
from mgtorch.envs.factory import make_env

TORQUE_LIMITS = np.array([87.0] * 4 + [12.0] * 3)  # N m, Franka's datasheet
SPEED_LIMITS = np.array([2.175] * 4 + [2.61] * 3)  # rad/s
N_RESETS = 200


class EveryPhysicsStep:
    """A `ManipulationEnv.monitor` that calls `look(data)` after each physics step of a control step."""

    def __init__(self, env, look) -> None:
        self.model, self.data, self.look = env.model, env.data, look

    def run_steps(self, n: int) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            self.look(self.data)


# --- robot placement ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["stack", "square"])
def test_robot_and_table_as_robosuite_places_them(task: str) -> None:
    env = make_env(task, "D0")
    m = env.model
    np.testing.assert_allclose(m.body("link0").pos, [-0.56, 0.0, 0.912])
    np.testing.assert_allclose(Q_HOME, [0, np.pi / 16, 0, -np.pi / 2 - np.pi / 3, 0, np.pi - 0.2, np.pi / 4])
    table = m.geom("table")
    np.testing.assert_allclose(table.size, [0.4, 0.4, 0.025])  # 0.8 x 0.8 m, 5 cm thick
    np.testing.assert_allclose(table.pos[:2], [0.0, 0.0])
    assert table.pos[2] + table.size[2] == pytest.approx(env.task.table_z)
    assert env.task.table_z == {"stack": 0.80, "square": 0.82}[task]
    starts = []
    for seed in range(20):  # robosuite's control site starts at about (-0.10, 0, 1.01)
        env.reset(seed=seed)
        starts.append(env.eef_pose()[:3, 3])
    np.testing.assert_allclose(np.mean(starts, axis=0), [-0.10, 0.0, 1.01], atol=0.01)
    # robosuite's Gaussian home noise (0.02 rad per joint) moves the hand by a few centimetres at most
    assert np.abs(np.stack(starts) - [-0.10, 0.0, 1.01]).max() < 0.05


# --- Square geometry ----------------------------------------------------------------------------------------
def _geom(m: mujoco.MjModel, name: str):
    return m.geom(name)


def test_square_geometry_is_robosuites() -> None:
    env = make_env("square", "D0")
    m = env.model
    peg = _geom(m, "peg_g")
    np.testing.assert_allclose(peg.size, [0.016, 0.016, 0.1])  # 32 mm square, 20 cm long
    env.reset(seed=0)
    assert env.object_pose("peg")[2, 3] == pytest.approx(0.85)
    assert env.object_pose("peg")[2, 3] + 0.1 - env.task.table_z == pytest.approx(0.13)  # 13 cm above the table
    walls = [_geom(m, f"nut_wall_{s}") for s in ("px", "nx", "py", "ny")]
    inner = min(abs(w.pos[0]) - w.size[0] for w in walls[:2])
    outer = max(abs(w.pos[0]) + w.size[0] for w in walls[:2])
    assert 2 * inner == pytest.approx(0.0455)  # the hole: 6.75 mm of clearance per side over the peg
    assert 2 * outer == pytest.approx(0.0875)
    assert all(2 * w.size[2] == pytest.approx(0.02) for w in walls)  # 20 mm thick
    handle = _geom(m, "nut_handle")
    np.testing.assert_allclose(handle.size, [0.02525, 0.015875, 0.01])  # 50.5 x 31.75 mm
    assert handle.pos[0] == pytest.approx(0.054)
    assert m.body("nut").mass[0] == pytest.approx(0.0158, abs=3e-4)
    np.testing.assert_allclose(handle.friction, [0.95, 0.3, 0.1])
    assert m.dof_damping[m.joint("nut_joint").dofadr[0]] == pytest.approx(0.0005)
    round_peg = _geom(m, "round_peg_g")
    assert round_peg.type == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(round_peg.size[:2], [0.02, 0.1])
    np.testing.assert_allclose(env.data.mocap_pos[m.body("round_peg").mocapid[0]], [0.23, -0.10, 0.85])


# --- reset distributions over many resets -------------------------------------------------------------------
RANGES = {  # (task, variant) -> {object: (x range, y range)}, about the table centre (TASKS.md)
    ("stack", "D0"): {"cubeA": ((-0.08, 0.08),) * 2, "cubeB": ((-0.08, 0.08),) * 2},
    ("stack", "D1"): {"cubeA": ((-0.20, 0.20),) * 2, "cubeB": ((-0.20, 0.20),) * 2},
    ("square", "D0"): {"nut": ((-0.115, -0.11), (0.11, 0.225))},
    ("square", "D1"): {"nut": ((-0.115, 0.115), (-0.255, 0.255)), "peg": ((-0.1, 0.3), (-0.2, 0.2))},
    ("square", "D2"): {"nut": ((-0.25, 0.25), (-0.25, 0.25)), "peg": ((-0.25, 0.25), (-0.25, 0.25))},
}


@pytest.mark.slow
@pytest.mark.parametrize("task,variant", list(RANGES), ids=[f"{t}-{v}" for t, v in RANGES])
def test_reset_distribution_spans_the_published_ranges(task: str, variant: str) -> None:
    env = make_env(task, variant)
    m = env.model
    robot_bodies = {m.body(n).id for n in ("link5", "link6", "link7", "hand", "left_finger", "right_finger")}
    xy: dict[str, list[np.ndarray]] = {name: [] for name in RANGES[task, variant]}
    yaws = []
    for seed in range(N_RESETS):
        env.reset(seed=seed)
        for name in xy:
            xy[name].append(env.object_pose(name)[:2, 3])
        R = env.object_pose(env.task.objects[0])[:3, :3]
        yaws.append(np.arctan2(R[1, 0], R[0, 0]))
        # nothing spawns inside the hand (the audit found pegs inside the fingers with the arm 11 cm too low)
        for c in env.data.contact[:env.data.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            assert not ({b1, b2} & robot_bodies), f"seed {seed}: the hand touches {m.body(b1).name}/{m.body(b2).name}"
    for name, ((x0, x1), (y0, y1)) in RANGES[task, variant].items():
        p = np.stack(xy[name])
        for k, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
            width, tol = hi - lo, 5e-4  # settling moves an object by well under 0.5 mm
            assert p[:, k].min() >= lo - tol and p[:, k].max() <= hi + tol, f"{name} axis {k} outside {lo, hi}"
            # uniform over the range: 200 draws leave no more than ~5% of it unvisited at either end
            if task != "square" or name != "nut" or variant != "D2":  # D2's nut is redrawn around the peg
                assert p[:, k].min() < lo + 0.05 * width and p[:, k].max() > hi - 0.05 * width, (name, k)
    assert np.ptp(np.mod(yaws, 2 * np.pi)) > 1.9 * np.pi, "the first object's yaw is uniform in (0, 2 pi)"


# --- Franka's limits ------------------------------------------------------------------------------------------
def test_joint_torque_limits_are_franka_and_enforced_every_physics_step() -> None:
    """MuJoCo clamps the total actuator torque of each arm joint (Cartesian law, null-space motors and gravity
    compensation together) to Franka's limits: a target 0.5 m and 2 rad away saturates them, never more."""
    env = make_env("stack", "D0")
    m, d = env.model, env.data
    dofs = env.arm_dofs
    for i, j in enumerate(ARM_JOINTS):
        jid = m.joint(j).id
        assert m.jnt_actfrclimited[jid]
        np.testing.assert_allclose(m.jnt_actfrcrange[jid], [-TORQUE_LIMITS[i], TORQUE_LIMITS[i]])
        assert m.jnt_actgravcomp[jid], f"{j}: gravity compensation must count against the torque limit"
    env.reset(seed=0)
    T = env.eef_pose()
    p_far = T[:3, 3] + np.array([0.3, -0.3, -0.2])
    R_far = np.array([[np.cos(2.0), -np.sin(2.0), 0], [np.sin(2.0), np.cos(2.0), 0], [0, 0, 1]]) @ T[:3, :3]
    env.controller.set_target(d, p_far, R_far)
    env.controller.place_reference(d)  # no rate limit: the largest torques the law can ask for
    peak = np.zeros(7)
    for _ in range(200):
        mujoco.mj_step(m, d)
        tau = np.abs(d.qfrc_actuator[dofs])
        assert (tau <= TORQUE_LIMITS + 1e-9).all(), f"torque {tau} over the limits"
        peak = np.maximum(peak, tau / TORQUE_LIMITS)
    assert peak.max() > 0.999, "the test never reached a limit: it would not catch a missing clamp"


def test_joint_stops_hold_within_a_milliradian() -> None:
    """A wrist turned into joint 7's stop by the controller, at its full 12 N m, stays within 1 mrad of it."""
    env = make_env("stack", "D0")
    m = env.model
    env.reset(seed=0)
    q7 = env.arm_qpos[6]
    hi = m.jnt_range[m.joint("joint7").id][1]
    T = env.eef_pose()
    highest = [-np.inf]  # joint 7's largest angle over every physics step

    def look(d: mujoco.MjData) -> None:
        highest[0] = max(highest[0], d.qpos[q7])

    env.monitor = EveryPhysicsStep(env, look)
    for k in range(120):  # keep asking the hand to turn further (joint 7 turns against the hand's yaw)
        yaw = -0.08 * (k + 1)
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ T[:3, :3]
        env.act_target(T[:3, 3], R, -1.0)
    worst = highest[0] - hi
    margin = m.jnt_margin[m.joint("joint7").id]  # the stop engages this far inside the published range
    assert worst > -margin - 1e-3, f"joint 7 never reached its stop ({worst:.4f} rad short): not testing"
    assert worst < 1e-3, f"joint 7 pushed {worst * 1e3:.2f} mrad past its stop"


def test_reference_rate_limit_keeps_the_wrist_under_its_speed_limit() -> None:
    """Saturated yaw actions (0.5 rad per 50 ms step asked) move the reference by at most max_ref_rot_speed per
    second and keep every joint under Franka's speed limits at every physics step."""
    env = make_env("stack", "D0")
    d, c = env.data, env.controller
    env.reset(seed=0)
    limit = env.cfg.controller.max_ref_rot_speed / env.cfg.control_hz  # rad per control step
    peak = np.zeros(7)

    def look(d: mujoco.MjData) -> None:
        peak[:] = np.maximum(peak, np.abs(d.qvel[env.arm_dofs]) / SPEED_LIMITS)

    env.monitor = EveryPhysicsStep(env, look)
    for k in range(24):
        q_before = d.mocap_quat[c.mocap_id].copy()
        sign = 1.0 if k < 12 else -1.0
        env.act(np.array([0, 0, 0, 0, 0, sign, -1.0]))
        moved = np.zeros(3)
        mujoco.mju_subQuat(moved, d.mocap_quat[c.mocap_id], q_before)
        assert np.linalg.norm(moved) <= limit + 1e-9, f"the reference turned {np.linalg.norm(moved):.3f} rad"
        assert np.linalg.norm(moved) > 0.9 * limit, "the reference should move at the limit while it binds"
    assert peak.max() < 1.0, f"joint speeds reached {peak.round(2)} of Franka's limits"
    assert peak[6] > 0.5, "the wrist hardly moved: the test would not catch a too-fast controller"


def test_placement_that_cannot_succeed_is_a_clear_error() -> None:
    """robosuite's sampler gives up after 5000 draws; so does ours, with the project's error naming the fix."""
    from mgtorch.envs.tasks.stack import sample_clear_of
    from mgtorch.errors import ConfigError

    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="no valid placement in 5000 draws.*widen them"):
        sample_clear_of(rng, lambda: rng.uniform(-0.01, 0.01, 2), [(np.zeros(2), 0.1)])
