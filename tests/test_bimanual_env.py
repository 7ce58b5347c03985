"""The two-arm rig (mgtorch/envs/bimanual/): two Pandas with their own controllers and Franka's torque limits,
robosuite's two-arm observation keys, 14-D actions, datagen_info per arm, and a state that replays bit for bit."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mgtorch.demos.bimanual import run_two_arm
from mgtorch.demos.bimanual_scripts import TWO_ARM_SCRIPTS
from mgtorch.envs.base import ARM_JOINTS, FINGER_JOINTS, ManipulationEnv
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.bimanual.registry import BIMANUAL_TASKS, get_bimanual_task
from mgtorch.envs.bimanual.scene import ARM_PREFIXES, BASE_OFFSETS_Y
from mgtorch.envs.registry import task_names
from mgtorch.errors import ConfigError, UnknownNameError

TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # Franka datasheet, N m


@pytest.fixture(scope="module")
def env() -> BimanualEnv:
    return BimanualEnv(task="two_arm_lift_tray")


def test_both_arms_carry_franka_torque_limits_and_the_speed_guard(env: BimanualEnv) -> None:
    m = env.model
    for prefix in ARM_PREFIXES:
        ids = [m.joint(prefix + j).id for j in ARM_JOINTS]
        assert np.array_equal(m.jnt_actfrcrange[ids, 1], TORQUE_LIMITS)
        assert m.jnt_actfrclimited[ids].all() and m.jnt_actgravcomp[ids].all()
        guard = [m.actuator(f"{prefix}speed_guard_pos_j{i}").id for i in range(1, 8)]
        assert (m.actuator_biasprm[guard, 2] < 0).all()  # the damper's slope, written by each arm's controller


def test_each_arms_joints_and_actuators_are_the_single_arm_models(env: BimanualEnv) -> None:
    """Joint by joint, both arms carry the single-arm scene's torque limits (actuatorfrcrange, limited, with
    gravity compensation counted in them), ranges, damping and armature; actuator by actuator, its control and force
    ranges, gains and biases (the speed guard's as each controller wrote them)."""
    single = ManipulationEnv(task="stack")
    s, m = single.model, env.model
    assert m.nu == 2 * s.nu and s.nu > 7  # every actuator is one arm's: Cartesian law, gripper, speed guard
    for prefix in ARM_PREFIXES:
        for j in ARM_JOINTS + FINGER_JOINTS:
            a, b = s.joint(j), m.joint(prefix + j)
            for field in ("jnt_actfrcrange", "jnt_actfrclimited", "jnt_actgravcomp", "jnt_range", "jnt_limited"):
                assert np.array_equal(getattr(s, field)[a.id], getattr(m, field)[b.id]), (prefix + j, field)
            assert s.dof_damping[a.dofadr[0]] == m.dof_damping[b.dofadr[0]]
            assert s.dof_armature[a.dofadr[0]] == m.dof_armature[b.dofadr[0]]
        for i in range(s.nu):
            k = m.actuator(prefix + s.actuator(i).name).id
            for field in ("actuator_ctrlrange", "actuator_forcerange", "actuator_forcelimited", "actuator_gainprm",
                          "actuator_biasprm", "actuator_gear"):
                assert np.array_equal(getattr(s, field)[i], getattr(m, field)[k]), (s.actuator(i).name, field)


def test_each_arm_is_the_single_arm_panda_placed_side_by_side(env: BimanualEnv) -> None:
    single = ManipulationEnv(task="stack")
    mujoco.mj_forward(single.model, single.data)
    d = mujoco.MjData(env.model)
    mujoco.mj_forward(env.model, d)
    for prefix, y in zip(ARM_PREFIXES, BASE_OFFSETS_Y, strict=True):
        base = d.xpos[env.model.body(prefix + "link0").id]
        assert np.allclose(base, single.data.xpos[single.model.body("link0").id] + [0.0, y, 0.0])
        assert env.model.body_mass[env.model.body(prefix + "link4").id] == single.model.body_mass[
            single.model.body("link4").id]


def test_a_saturating_command_is_clamped_to_the_torque_limits_on_both_arms(env: BimanualEnv) -> None:
    env.reset(seed=1)
    T = env.eef_poses()
    T[0, :3, 3] += [0.4, -0.3, -0.3]  # far targets: the law asks for more than the joints may give
    T[1, :3, 3] += [0.4, 0.3, 0.3]
    m, d = env.model, env.data
    peak = np.zeros((2, 7))
    for _ in range(4):
        for arm in env.arms:
            arm.controller.set_target(d, T[env.arms.index(arm), :3, 3], T[env.arms.index(arm), :3, :3])
            arm.controller.place_reference(d)  # jump the reference: the hardest case for the clamp
        for _ in range(env.n_substeps):
            mujoco.mj_step(m, d)
            for a, arm in enumerate(env.arms):
                peak[a] = np.maximum(peak[a], np.abs(d.qfrc_actuator[arm.dofs]))
    assert (peak <= TORQUE_LIMITS + 1e-9).all()
    assert (peak[:, :4] > 0.5 * TORQUE_LIMITS[:4]).any()  # the command did saturate something


def test_observation_keys_and_datagen_info(env: BimanualEnv) -> None:
    obs = env.reset(seed=0)
    for prefix in ARM_PREFIXES:
        for key, n in (("eef_pos", 3), ("eef_quat", 4), ("gripper_qpos", 2), ("joint_pos", 7),
                       ("joint_pos_cos", 7), ("joint_pos_sin", 7), ("joint_vel", 7)):
            assert obs[prefix + key].shape == (n,)
        assert np.allclose(obs[prefix + "eef_pos"], env.eef_pose(ARM_PREFIXES.index(prefix))[:3, 3])
    info = env.datagen_info()
    assert info["eef_pose"].shape == (2, 4, 4) and info["target_pose"].shape == (2, 4, 4)
    assert info["gripper_action"].shape == (2,)
    action = np.zeros(14)
    action[[6, 13]] = (1.0, -1.0)
    action[2] = 0.5  # robot0 up 2.5 cm, robot1 still
    before = env.eef_poses()
    env.act(action)
    info = env.datagen_info()
    assert np.allclose(info["gripper_action"], (1.0, -1.0))
    assert np.isclose(info["target_pose"][0, 2, 3] - before[0, 2, 3], 0.5 * env.cfg.controller.max_dpos)
    assert np.allclose(info["target_pose"][1, :3, 3], before[1, :3, 3])
    with pytest.raises(ConfigError, match=r"shape \(14,\)"):
        env.act(np.zeros(7))


def test_a_state_and_the_actions_after_it_replay_bit_for_bit(env: BimanualEnv) -> None:
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (15, 14))
    s0 = env.get_state()
    first = []
    for a in actions:
        env.act(a)
        first.append(env.get_state())
    env.set_state(s0)
    assert np.allclose(env.last_targets[:, :3, 3], env.data.mocap_pos)
    for a, s in zip(actions, first, strict=True):
        env.act(a)
        assert np.array_equal(env.get_state(), s)


def test_two_arm_tasks_have_their_own_registry() -> None:
    assert not set(BIMANUAL_TASKS) & set(task_names())
    assert sorted(TWO_ARM_SCRIPTS) == sorted(BIMANUAL_TASKS)
    with pytest.raises(UnknownNameError, match="two_arm_lift_tray"):
        get_bimanual_task("two_arm_tower")
    with pytest.raises(ConfigError, match="perturb"):
        BimanualEnv(task="two_arm_lift_tray", perturb="dynamic")


@pytest.mark.parametrize("task", sorted(BIMANUAL_TASKS))
def test_the_demonstrator_succeeds_nine_times_in_ten_on_d0(task: str) -> None:
    env = BimanualEnv(task=task)
    wins = 0
    for i in range(10):
        env.reset(seed=100 + i)
        _, ok = run_two_arm(env, TWO_ARM_SCRIPTS[task](env, np.random.default_rng(i)), env.task.horizon)
        wins += ok
    assert wins >= 9


def test_a_two_arm_files_env_args_rebuild_the_two_arm_env(env: BimanualEnv) -> None:
    """What playback, states_to_obs and the validity tool call on a file's env_args gives back the two-arm scene:
    the same model size, and a stored state restored there reads back unchanged."""
    from mgtorch.envs.from_file import env_from_args

    env.reset(seed=3)
    rebuilt = env_from_args(env.env_args(), "two_arm.hdf5")
    assert isinstance(rebuilt, BimanualEnv) and (rebuilt.model.nq, rebuilt.model.nu) == (env.model.nq, env.model.nu)
    rebuilt.set_state(env.get_state())
    np.testing.assert_array_equal(rebuilt.get_state(), env.get_state())
