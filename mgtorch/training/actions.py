"""Action spaces a policy can be trained in, and how a rollout applies each one.

- ``delta`` (the dataset's own actions, robosuite OSC_POSE delta convention, 7-D): position and axis-angle
  offsets from the *measured* end-effector pose, scaled to [-1, 1], and the gripper (mgtorch/envs/controller.py).
- ``absolute`` (10-D): the controller target pose itself, as Diffusion Policy trains on robomimic's "abs" actions:
  target position [3] (world, metres), target rotation in the 6-D representation [6] (first two columns of the
  matrix, :func:`mgtorch.rotation6d.matrix_to_rot6d`), gripper [1]. The targets are each step's
  ``datagen_info/target_pose`` (the target the executed delta action produced, noise included), so replaying them
  reproduces the recorded episode. A rollout turns a predicted target back into the delta action that reaches
  it from the measured pose, clipped to the controller's per-step range as the recorded actions were.

Two-arm tasks (mgtorch/envs/bimanual/) concatenate one such block per arm, robot0's first: 14-D delta actions
(the env's own), 20-D absolute ones, each arm's target turned into its delta by its own controller.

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
    from mgtorch.envs.controller import OSCController

DELTA_DIM = 7  # one arm's env action: position delta 3, axis-angle delta 3, gripper 1
ABSOLUTE_DIM = 10  # one arm's target position 3, rot6d 6, gripper 1


def check_action_space(name: str) -> str:
    if name not in ACTION_SPACES:
        raise ConfigError(f"action_space must be one of {list(ACTION_SPACES)}, got {name!r}")
    return name


def action_width(action_space: str, arms: int) -> int:
    """A policy's action width in ``action_space`` for ``arms`` arms (each arm's block after the other's)."""
    return arms * (DELTA_DIM if action_space == "delta" else ABSOLUTE_DIM)


def absolute_actions(target_pose: np.ndarray, actions: np.ndarray, where: str = "") -> np.ndarray:
    """``[T, 10 * arms]`` float32 absolute actions from ``target_pose`` and the delta ``actions [T, 7 * arms]``
    (their gripper columns); ``target_pose``: ``[T, 4, 4]`` (one arm) or ``[T, arms, 4, 4]`` (a two-arm file's
    ``datagen_info/target_pose``). Arm a's 10 values follow arm a - 1's, as its 7 delta values do."""
    target_pose, actions = np.asarray(target_pose), np.asarray(actions)
    arms = actions.shape[1] // DELTA_DIM if actions.ndim == 2 else 0
    T = len(actions)
    poses_ok = target_pose.shape in ({(T, 4, 4), (T, 1, 4, 4)} if arms == 1 else {(T, arms, 4, 4)})
    if arms < 1 or actions.shape[1] != arms * DELTA_DIM or not poses_ok:
        raise DatasetError(f"{where}: absolute actions need datagen_info/target_pose [T, 4, 4] and actions [T, 7] "
                           f"(two arms: [T, 2, 4, 4] and [T, 14]), got {list(target_pose.shape)} and "
                           f"{list(actions.shape)}")
    check_finite(target_pose, f"{where} datagen_info/target_pose", "repair or drop this demo, or train it with "
                 "action_space=delta")
    poses = torch.from_numpy(target_pose.astype(np.float64)).reshape(T, arms, 4, 4)
    grippers = torch.from_numpy(actions.astype(np.float64)).reshape(T, arms, DELTA_DIM)[..., 6:7]
    out = torch.cat([poses[..., :3, 3], matrix_to_rot6d(poses[..., :3, :3]), grippers], dim=-1)  # [T, arms, 10]
    return out.reshape(T, arms * ABSOLUTE_DIM).numpy().astype(np.float32)


def absolute_to_target(action: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """One arm's absolute action ``[10]`` -> (target position [3], target rotation [3, 3], gripper in [-1, 1])."""
    a = torch.from_numpy(np.asarray(action, dtype=np.float64))
    return a[:3].numpy(), rot6d_to_matrix(a[3:9]).numpy(), float(np.clip(a[9].item(), -1.0, 1.0))


def controllers(env: ManipulationEnv) -> list[OSCController]:
    """The env's arm controllers in action order (robot0 first)."""
    arms = getattr(env, "arms", None)  # BimanualEnv's, one per arm
    return [arm.controller for arm in arms] if arms else [env.controller]


def step_env(env: ManipulationEnv, action: np.ndarray, action_space: str) -> tuple[dict, float, bool, dict]:
    """One control step of ``env`` with a policy's raw action in ``action_space`` (every arm's, robot0 first)."""
    if action_space == "delta":
        return env.step(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
    deltas = []
    for ctrl, arm_action in zip(controllers(env), np.reshape(action, (-1, ABSOLUTE_DIM)), strict=True):
        p, R, gripper = absolute_to_target(arm_action)
        # clipped to the per-step range, as recorded actions are
        deltas.append(np.concatenate([ctrl.target_to_delta(env.data, p, R), [gripper]]))
    return env.step(np.concatenate(deltas))
