"""The environment and its controller read MuJoCo's arrays at the right addresses, and keep no views of them.

A joint's coordinates (qpos, `jnt_qposadr`) and velocities (qvel and Jacobian columns, `jnt_dofadr`) are indexed
apart; they coincide only while no free joint (7 coordinates, 6 velocities) comes before the arm. The shipped
scenes put the robot first, so the check builds the Stack scene with its cubes moved before the robot in the MJCF.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mgtorch.envs.base import ARM_JOINTS, Q_HOME, ManipulationEnv
from mgtorch.envs.controller import ControllerConfig, OSCController
from mgtorch.envs.registry import TASKS
from mgtorch.envs.tasks.stack import Stack
from tests.layouts import OBJECT_OBS


def objects_first_xml(tmp_path: Path) -> Path:
    """Stack's scene with the robot included after the cubes: their free joints take qpos 0-13 and dofs 0-11."""
    xml = Stack.xml_file.read_text()
    assets = (Stack.xml_file.parent / "../assets").resolve()
    assert '<include file="../assets/panda.xml"/>' in xml
    xml = xml.replace('<include file="../assets/panda.xml"/>', "")
    xml = xml.replace("</worldbody>", f'</worldbody>\n  <include file="{assets}/panda.xml"/>')
    path = tmp_path / "stack_objects_first.xml"
    path.write_text(xml.replace("../assets/", f"{assets}/"))
    return path


@pytest.fixture
def objects_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The name of a registered task: Stack in the objects-first scene."""
    task = type("ObjectsFirstStack", (Stack,), {"name": "stack_objects_first", "xml_file": objects_first_xml(tmp_path)})
    monkeypatch.setitem(TASKS, task.name, task)
    return task.name


def test_the_scene_really_puts_free_joints_before_the_arm(objects_first: str) -> None:
    m = ManipulationEnv(task=objects_first).model
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.body(m.jnt_bodyid[0]).name == "cubeA"
    assert (m.joint("joint1").qposadr[0], m.joint("joint1").dofadr[0]) == (14, 12)


def test_controller_indexes_qpos_and_dofs_of_the_arm_by_their_own_addresses(objects_first: str) -> None:
    """The controller's arm coordinates and velocities are data.joint(name).qpos / .qvel, and its null-space
    torque (from q and the Jacobian's arm columns) equals the one of the robot-first scene in the same state."""
    torques = []
    for task in ("stack", objects_first):
        env = ManipulationEnv(task=task)
        m, d = env.model, env.data
        ctrl = OSCController(m, ControllerConfig(), ARM_JOINTS, Q_HOME)
        q = Q_HOME + np.linspace(-0.2, 0.2, 7)  # away from home, so the null-space torque is not ~0
        for name, qi, vi in zip(ARM_JOINTS, q, np.arange(1.0, 8.0), strict=True):
            d.joint(name).qpos, d.joint(name).qvel = qi, vi
        mujoco.mj_forward(m, d)
        np.testing.assert_array_equal(d.qpos[ctrl.qpos_ids], [d.joint(n).qpos[0] for n in ARM_JOINTS])
        np.testing.assert_array_equal(d.qvel[ctrl.dof_ids], [d.joint(n).qvel[0] for n in ARM_JOINTS])
        np.testing.assert_array_equal(d.qpos[env.arm_qpos], q)
        p, R = ctrl.eef_pose(d)
        ctrl.set_target(d, p, R)  # updates the null-space torque
        torques.append(d.ctrl[ctrl.null_acts].copy())
    assert np.abs(torques[0]).max() > 0.1
    np.testing.assert_allclose(torques[1], torques[0], rtol=0, atol=1e-9)


def test_env_observes_and_holds_the_arm_behind_free_joints(objects_first: str) -> None:
    """The same seed gives the same scene in both layouts; the observed joints are data.joint(name).qpos, and
    holding the pose for a second moves the arm the same way (the null space pulls towards home in both)."""
    envs = [ManipulationEnv(task=task) for task in ("stack", objects_first)]
    hold = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    joints = []
    for env in envs:
        obs = env.reset(seed=3)
        np.testing.assert_array_equal(obs["robot0_joint_pos"], [env.data.joint(n).qpos[0] for n in ARM_JOINTS])
        np.testing.assert_array_equal(obs["robot0_joint_vel"], [env.data.joint(n).qvel[0] for n in ARM_JOINTS])
        for _ in range(20):
            obs, *_ = env.step(hold)
        joints.append(obs["robot0_joint_pos"])
    np.testing.assert_allclose(envs[1].object_pose("cubeA"), envs[0].object_pose("cubeA"), atol=1e-6)
    np.testing.assert_allclose(joints[1], joints[0], rtol=0, atol=1e-6)


def test_object_quaternion_sign_follows_the_previous_observation_not_mujocos_buffer() -> None:
    """Writing -q for a cube's free joint (the same rotation) must not flip its observed quaternion: the sign
    reference is the previous observation, a copy, not a view of MuJoCo's xquat that the write changes too."""
    env = ManipulationEnv(task="stack")
    iq = OBJECT_OBS["stack"][1]["cubeA"][1]
    for seed in range(4):  # scenes whose first observation keeps MuJoCo's sign, and ones where it flips
        obs = env.reset(seed=seed)
        qa = obs["object"][iq:iq + 4]
        adr = env.model.jnt_qposadr[env.model.body("cubeA").jntadr[0]]
        env.data.qpos[adr + 3:adr + 7] *= -1.0
        mujoco.mj_forward(env.model, env.data)
        np.testing.assert_allclose(env.observation()["object"][iq:iq + 4], qa, atol=1e-12)
