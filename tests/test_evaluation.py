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


def test_evaluate_returns_a_rate(demo_file: Path) -> None:
    ds = SequenceDataset(demo_file, seq_len=1)
    policy = make_policy("bc", None, ds.obs_dim, ds.action_dim)
    policy.fit_normalizers(*ds.all_steps())
    rate = evaluate(policy, "stack", "D0", episodes=1, horizon=20, seed=0)
    assert 0.0 <= rate <= 1.0


class _Replay(torch.nn.Module):
    """Replays recorded demos open loop, one per batch row: episode k of an evaluation gets demo k's actions."""

    def __init__(self, actions: list[np.ndarray], batch: int, obs_dim: int, action_space: str = "delta") -> None:
        super().__init__()
        self.actions, self.batch, self.obs_dim, self.resets, self.seen = actions, batch, obs_dim, -1, []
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


def test_batched_rollouts_are_the_sequential_ones(demo_file: Path) -> None:
    """Scripted demos recorded from reset seeds 0, 1, 2 replay to success whether their rollouts run one at a
    time or in lockstep batches; an episode that ended stops stepping while the rest of its batch goes on."""
    with h5py.File(demo_file) as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        assert [int(f["data"][n].attrs["seed"]) for n in names] == [0, 1, 2]
        actions = [f["data"][n]["actions"][:] for n in names]
        # a rollout ends at the first success; the demos go on success_hold_steps more steps
        lengths = [int(np.argmax(f["data"][n]["rewards"][:])) + 1 for n in names]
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
