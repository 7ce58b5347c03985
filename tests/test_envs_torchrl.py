"""The TorchRL environment (mgtorch/envs/torchrl.py) against torchrl's own spec check and ManipulationEnv itself."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch
from torchrl._utils import seed_generator
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.bimanual.registry import BIMANUAL_TASKS
from mgtorch.envs.registry import TASKS, get_task
from mgtorch.envs.torchrl import make_torchrl_env
from mgtorch.errors import ConfigError, UnknownNameError

OBS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_joint_pos", "robot0_joint_pos_cos",
            "robot0_joint_pos_sin", "robot0_joint_vel", "object")


def _actions(n: int, seed: int) -> torch.Tensor:
    """n smooth random delta actions in [-1, 1] (a random walk, so the arm moves somewhere rather than jitters)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.3, (n, 7)).cumsum(axis=0)
    return torch.from_numpy(np.clip(steps, -1.0, 1.0)).float()


def _reference(task: str, variant: str, seed: int, actions: torch.Tensor, horizon: int) -> list[dict]:
    """ManipulationEnv reset with ``seed`` and stepped with ``actions`` (as float64), to the horizon or success."""
    env = ManipulationEnv(task=task, variant=variant)
    obs = env.reset(seed=seed)
    out = [{"obs": obs, "state": env.get_state()}]
    for t, a in enumerate(actions):
        obs, reward, success, _ = env.step(a.double().numpy())
        out.append({"obs": obs, "state": env.get_state(), "reward": reward, "success": success,
                    "truncated": t + 1 >= horizon and not success})
        if success or t + 1 >= horizon:
            break
    return out


@pytest.mark.parametrize("task", TASKS.names())
def test_check_env_specs_every_registered_task(task: str) -> None:
    for variant in get_task(task).variants:
        env = make_torchrl_env(task, variant)
        check_env_specs(env, seed=0)
        assert set(env.observation_spec.keys()) == {*OBS_KEYS, "success"}
        ref = ManipulationEnv(task=task, variant=variant).reset(seed=0)
        for key in OBS_KEYS:  # sizes from the task: Square's object vector is not Stack's
            assert tuple(env.observation_spec[key].shape) == ref[key].shape, (task, variant, key)
        assert (env.action_spec.space.low == -1).all() and (env.action_spec.space.high == 1).all()
        assert env.action_spec.shape == (7,)
        env.close()


def test_rollout_equals_manipulation_env_bit_for_bit() -> None:
    horizon, seed = 25, 7
    actions = _actions(horizon, seed=1)
    env = make_torchrl_env("stack", "D0", horizon=horizon, obs_dtype=torch.float64)
    env.set_seed(seed)
    td = env.reset()
    ref = _reference("stack", "D0", seed, actions, horizon)
    for key in OBS_KEYS:
        np.testing.assert_array_equal(td[key].numpy(), ref[0]["obs"][key])
    np.testing.assert_array_equal(env.env.get_state(), ref[0]["state"])
    for t, step in enumerate(ref[1:]):
        td["action"] = actions[t]
        td = env.step(td)["next"]
        for key in OBS_KEYS:
            np.testing.assert_array_equal(td[key].numpy(), step["obs"][key], err_msg=f"step {t} {key}")
        np.testing.assert_array_equal(env.env.get_state(), step["state"])
        assert td["reward"].item() == step["reward"]
        assert td["terminated"].item() == td["success"].item() == step["success"]
        assert td["truncated"].item() == step["truncated"]
        assert td["done"].item() == (step["success"] or step["truncated"])
    assert td["done"].item(), "the rollout ends at the horizon"
    # float32 observations (the default) are the same values rounded
    env32 = make_torchrl_env("stack", "D0", horizon=horizon)
    env32.set_seed(seed)
    td32 = env32.reset()
    for key in OBS_KEYS:
        np.testing.assert_array_equal(td32[key].numpy(), ref[0]["obs"][key].astype(np.float32))


@pytest.mark.parametrize("task", BIMANUAL_TASKS.names())
def test_a_two_arm_task_is_bimanual_env_behind_the_specs(task: str) -> None:
    """A two-arm task's TorchRL env checks against torchrl's specs with both arms' observation keys and a 14-D
    action, and steps as its BimanualEnv does, bit for bit."""
    env = make_torchrl_env(task, "D0", obs_dtype=torch.float64)
    assert isinstance(env.env, BimanualEnv) and env.action_spec.shape == (14,)
    check_env_specs(env, seed=0)
    two_arm = {k.replace("robot0_", f"robot{a}_") for k in OBS_KEYS for a in (0, 1)}
    assert set(env.observation_spec.keys()) == {*two_arm, "success"}
    actions = torch.cat([_actions(8, seed=2), _actions(8, seed=3)], dim=1)  # each arm its own walk
    ref = BimanualEnv(task=task)
    ref.reset(seed=5)
    env.set_seed(5)
    td = env.reset()
    for a in actions:
        td["action"] = a
        td = env.step(td)["next"]
        obs = ref.step(a.double().numpy())[0]
        for key in two_arm:
            np.testing.assert_array_equal(td[key].numpy(), obs[key], err_msg=key)
    start = BimanualEnv(task=task)
    start.reset(seed=5)
    for arm in (0, 1):  # both arms moved
        assert np.linalg.norm(ref.eef_pose(arm)[:3, 3] - start.eef_pose(arm)[:3, 3]) > 0.01
    env.close()


def test_set_seed_gives_manipulation_env_resets_in_sequence() -> None:
    env = make_torchrl_env("square", "D1", obs_dtype=torch.float64)
    env.set_seed(11)
    first, second = env.reset(), env.reset()
    ref = ManipulationEnv(task="square", variant="D1")
    np.testing.assert_array_equal(first["object"].numpy(), ref.reset(seed=11)["object"])
    np.testing.assert_array_equal(second["object"].numpy(), ref.reset(seed=12)["object"])
    env.set_seed(11)
    np.testing.assert_array_equal(env.reset()["object"].numpy(), first["object"].numpy())


def _step_batched(batched, actions: torch.Tensor) -> list[torch.Tensor]:
    td = batched.reset()
    objects = [td["object"].clone()]
    for a in actions:
        td["action"] = a
        td = batched.step(td)["next"]
        objects.append(td["object"].clone())
    return objects


@pytest.mark.slow
def test_parallel_env_equals_serial_runs() -> None:
    seed, steps = 3, 12
    make = partial(make_torchrl_env, "stack", "D0", obs_dtype=torch.float64)
    actions = torch.stack([_actions(steps, seed=0), _actions(steps, seed=1)], dim=1)  # [T, 2, 7]
    parallel = ParallelEnv(2, make)
    parallel.set_seed(seed)
    par = _step_batched(parallel, actions)
    parallel.close()
    serial = SerialEnv(2, make)
    serial.set_seed(seed)
    ser = _step_batched(serial, actions)
    serial.close()
    # each worker is one environment seeded as torchrl seeds workers: seed, then seed_generator(seed)
    for i, worker_seed in enumerate((seed, seed_generator(seed))):
        ref = _reference("stack", "D0", worker_seed, actions[:, i], horizon=400)
        for t in range(steps + 1):
            np.testing.assert_array_equal(par[t][i].numpy(), ref[t]["obs"]["object"], err_msg=f"worker {i} step {t}")
            np.testing.assert_array_equal(ser[t][i].numpy(), ref[t]["obs"]["object"])
    assert not np.array_equal(par[0][0].numpy(), par[0][1].numpy()), "the two workers got different scenes"


def test_bad_arguments_name_the_problem() -> None:
    with pytest.raises(UnknownNameError, match="unknown task"):
        make_torchrl_env("stak", "D0")
    with pytest.raises(UnknownNameError, match="no variant"):
        make_torchrl_env("stack", "D7")
    with pytest.raises(ConfigError, match="horizon"):
        make_torchrl_env("stack", "D0", horizon=0)
    with pytest.raises(ConfigError, match="unknown environment option"):
        make_torchrl_env("stack", "D0", camras=("agentview",))
