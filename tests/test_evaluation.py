"""Closed-loop evaluation: rollouts one at a time and in lockstep batches."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import torch

from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError
from mgtorch.training.actions import step_env
from mgtorch.training.dataset import SequenceDataset
from mgtorch.training.evaluation import evaluate, rollout_successes
from models.registry import make_policy


class _Replay(torch.nn.Module):
    """Replays recorded demos open loop, one per batch row: episode k of an evaluation gets demo k's actions."""

    def __init__(self, actions: list[np.ndarray], batch: int, obs_dim: int, action_space: str = "delta") -> None:
        super().__init__()
        self.actions, self.batch, self.obs_dim, self.resets, self.seen = actions, batch, obs_dim, -1, []
        self.action_dim = actions[0].shape[1]
        self.cfg = SimpleNamespace(action_space=action_space)

    def reset(self) -> None:
        self.resets += 1
        self.step = 0
        self.seen.append([])

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        first = self.resets * self.batch
        assert obs.shape[0] == min(self.batch, len(self.actions) - first)
        self.seen[-1].append(obs.clone())
        rows = [a[self.step] if self.step < len(a) else np.zeros(a.shape[1])
                for a in self.actions[first:first + obs.shape[0]]]
        self.step += 1
        return torch.from_numpy(np.stack(rows))


def _demo_actions(demo_file: Path) -> tuple[list[np.ndarray], list[int]]:
    """The scripted demos' actions (recorded from reset seeds 0, 1, 2, the scenes an evaluation with seed 0 resets
    to) and the step each first succeeds at (a rollout ends there; a demo goes on success_hold_steps more)."""
    with h5py.File(demo_file) as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        assert [int(f["data"][n].attrs["seed"]) for n in names] == [0, 1, 2]
        actions = [f["data"][n]["actions"][:] for n in names]
        lengths = [int(np.argmax(f["data"][n]["rewards"][:])) + 1 for n in names]
    return actions, lengths


def test_evaluate_reports_the_fraction_of_rollouts_that_succeed(demo_file: Path) -> None:
    """Replaying each scene's successful demo open loop scores 1.0; a policy that sends zeros (the arm holds
    still, the gripper half closed) scores 0.0 at the task's full horizon; zeros in one of the three scenes, 2/3.
    Each run gets a new replay policy, since a replay counts its resets to know which demos a batch gets."""
    actions, lengths = _demo_actions(demo_file)
    obs_dim = SequenceDataset(demo_file).obs_dim
    horizon = max(lengths) + 20
    zeros = np.zeros((1, 7))
    assert evaluate(_Replay(actions, 3, obs_dim), "stack", "D0", episodes=3, horizon=horizon, seed=0) == 1.0
    assert evaluate(_Replay([zeros] * 3, 3, obs_dim), "stack", "D0", episodes=3, seed=0) == 0.0
    mixed = [actions[0], zeros, actions[2]]
    assert evaluate(_Replay(mixed, 3, obs_dim), "stack", "D0", episodes=3, horizon=horizon, seed=0) == pytest.approx(
        2 / 3)
    assert evaluate(_Replay(actions, 3, obs_dim), "stack", "D0", episodes=0) == 0.0  # nothing rolled out
    ds = SequenceDataset(demo_file, seq_len=1)  # a real network through the same path: 20 steps cannot stack
    policy = make_policy("bc", None, ds.obs_dim, ds.action_dim)
    policy.fit_normalizers(*ds.all_steps())
    assert evaluate(policy, "stack", "D0", episodes=2, horizon=20, seed=0) == 0.0


def test_batched_rollouts_are_the_sequential_ones(demo_file: Path) -> None:
    """Scripted demos recorded from reset seeds 0, 1, 2 replay to success whether their rollouts run one at a
    time or in lockstep batches; an episode that ended stops stepping while the rest of its batch goes on."""
    actions, lengths = _demo_actions(demo_file)
    assert all(n < len(a) for n, a in zip(lengths, actions, strict=True))
    assert len(set(lengths)) > 1  # so some rows end before the others in a batch
    obs_dim = SequenceDataset(demo_file).obs_dim  # what the rollouts must hand the policy
    for batch in (1, 2, 3):
        policy = _Replay(actions, batch, obs_dim)
        assert rollout_successes(policy, "stack", "D0", 3, horizon=max(lengths) + 20, seed=0, batch=batch) == [
            True, True, True]
        assert policy.resets + 1 == -(-3 // batch)  # one reset per batch
        calls = policy.seen[-1] if batch == 3 else None
        if calls is not None:  # all three in one batch: it ran until the longest demo's success
            assert len(calls) == max(lengths)
            for row, n in enumerate(lengths):
                frozen = [c[row] for c in calls[n:]]  # the observation after its last step, kept in place
                assert all(torch.equal(frozen[0], x) for x in frozen)
                assert n == len(calls) or not torch.equal(calls[n - 1][row], calls[n][row])
    with pytest.raises(ConfigError, match="batch"):
        evaluate(_Replay(actions, 1, obs_dim), "stack", "D0", 3, batch=0)
    with pytest.raises(ConfigError, match=f"takes {obs_dim + 1}-dim observations but stack D0 gives {obs_dim}-dim"):
        evaluate(_Replay(actions, 1, obs_dim + 1), "stack", "D0", 1)


def test_absolute_actions_replay_the_demos(demo_file: Path) -> None:
    """The absolute actions (each step's controller target, datagen_info/target_pose) of the scripted demos, rolled
    out through the evaluation's stepping (target -> delta from the measured pose), reach success like the demos'
    own delta actions, and retrace the recorded end-effector path to float32 rounding."""
    ds = SequenceDataset(demo_file, seq_len=1, split="all", action_space="absolute")
    assert ds.action_dim == 10
    with h5py.File(demo_file) as f:  # a rollout ends at the first success
        lengths = [int(np.argmax(f["data"][f"demo_{i}"]["rewards"][:])) + 1 for i in range(len(ds.actions))]
    policy = _Replay(ds.actions, 3, ds.obs_dim, action_space="absolute")
    assert rollout_successes(policy, "stack", "D0", 3, horizon=max(lengths) + 20, seed=0, batch=3) == [True] * 3
    recorded = SequenceDataset(demo_file, seq_len=1, split="all").obs
    for row, n in enumerate(lengths):  # the observations the policy was handed, against the recorded ones
        seen = torch.stack([c[row] for c in policy.seen[-1][:n]]).numpy()
        assert np.abs(seen - recorded[row][:n]).max() < 1e-5
    # a target the policy moves half a metre away is clipped to the controller's per-step range, as recorded
    # actions are: one step of such a target moves the hand no further than a full-scale delta action does
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    p0, R0 = env.controller.eef_pose(env.data)
    far = np.concatenate([p0 + [0.5, 0.0, 0.0], R0[:, 0], R0[:, 1], [-1.0]])
    step_env(env, far, "absolute")
    moved = env.controller.eef_pose(env.data)[0][0] - p0[0]
    env.reset(seed=0)
    env.step(np.array([1.0, 0, 0, 0, 0, 0, -1.0]))
    assert moved == pytest.approx(env.controller.eef_pose(env.data)[0][0] - p0[0], abs=1e-9)
    assert 0.0 < moved <= env.controller.cfg.max_dpos
