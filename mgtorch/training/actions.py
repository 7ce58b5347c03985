"""Action spaces a policy can be trained in, and how a rollout applies each one.

- ``delta`` (the dataset's own actions, robosuite OSC_POSE delta convention, 7-D): position and axis-angle
  offsets from the *measured* end-effector pose, scaled to [-1, 1], and the gripper (mgtorch/envs/controller.py).
- ``absolute`` (10-D): the controller target pose itself, as Diffusion Policy trains on robomimic's "abs" actions:
  target position [3] (world, metres), target rotation in the 6-D representation [6] (first two columns of the
  matrix, :func:`mgtorch.rotation6d.matrix_to_rot6d`), gripper [1]. The targets are each step's
  ``datagen_info/target_pose`` (the target the executed delta action produced, noise included), so replaying them
  reproduces the recorded episode. A rollout turns a predicted target back into the delta action that reaches
  it from the measured pose, clipped to the controller's per-step range as the recorded actions were.

Why both: a delta action depends on how far the measured pose lags the target, i.e. on the arm's velocity, which
low-dim observations show only through the observation history (diffusion with one observation step instead of two
fell from 56-78% to 12-20% on Stack D0 with deltas); an absolute target leaves that lag to the controller. Measured
on Stack D0 at the CPU budgets of docs/results_history.md, neither space beat the other.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from mgtorch.data.robomimic_io import check_finite
from mgtorch.errors import ConfigError, DatasetError
from mgtorch.rotation6d import matrix_to_rot6d, rot6d_to_matrix
from models.base import ACTION_SPACES

if TYPE_CHECKING:
    from mgtorch.envs.base import ManipulationEnv

DELTA_DIM = 7  # the env's action: position delta 3, axis-angle delta 3, gripper 1
ABSOLUTE_DIM = 10  # target position 3, rot6d 6, gripper 1


def check_action_space(name: str) -> str:
    if name not in ACTION_SPACES:
        raise ConfigError(f"action_space must be one of {list(ACTION_SPACES)}, got {name!r}")
    return name


def absolute_actions(target_pose: np.ndarray, actions: np.ndarray, where: str = "") -> np.ndarray:
    """``[T, 10]`` float32 absolute actions from ``target_pose [T, 4, 4]`` and the delta ``actions [T, 7]`` (their
    gripper column)."""
    target_pose, actions = np.asarray(target_pose), np.asarray(actions)
    if target_pose.shape != (len(actions), 4, 4) or actions.ndim != 2 or actions.shape[1] != DELTA_DIM:
        raise DatasetError(f"{where}: absolute actions need datagen_info/target_pose [T, 4, 4] and actions [T, 7], "
                           f"got {list(target_pose.shape)} and {list(actions.shape)}")
    check_finite(target_pose, f"{where} datagen_info/target_pose", "repair or drop this demo, or train it with "
                 "action_space=delta")
    T = torch.from_numpy(target_pose.astype(np.float64))
    out = torch.cat([T[:, :3, 3], matrix_to_rot6d(T[:, :3, :3]), torch.from_numpy(actions[:, 6:7].astype(np.float64))],
                    dim=1)
    return out.numpy().astype(np.float32)


def absolute_to_target(action: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """One absolute action ``[10]`` -> (target position [3], target rotation [3, 3], gripper in [-1, 1])."""
    a = torch.from_numpy(np.asarray(action, dtype=np.float64))
    return a[:3].numpy(), rot6d_to_matrix(a[3:9]).numpy(), float(np.clip(a[9].item(), -1.0, 1.0))


def step_env(env: ManipulationEnv, action: np.ndarray, action_space: str) -> tuple[dict, float, bool, dict]:
    """One control step of ``env`` with a policy's raw action in ``action_space``."""
    if action_space == "delta":
        return env.step(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
    p, R, gripper = absolute_to_target(action)
    delta = env.controller.target_to_delta(env.data, p, R)  # clipped to the per-step range, as recorded actions are
    return env.step(np.concatenate([delta, [gripper]]))
