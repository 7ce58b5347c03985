"""Closed-loop evaluation (rollouts in lockstep batches) and the validation loss on held-out windows."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.factory import make_env
from mgtorch.errors import ConfigError
from mgtorch.render import VideoWriter, offscreen_available
from mgtorch.training.actions import action_width, controllers, step_env
from mgtorch.training.dataset import SequenceDataset, obs_vector
from mgtorch.training.image_dataset import image_keys
from mgtorch.training.precision import autocast
from models.base import Observation, PolicyBase

EVAL_BATCH = 50  # rollouts stepped in lockstep, the policy called once per control step for all of them
# The evaluation scenes: episode i of every evaluation (during training and mode=eval) resets with scene seed
# EVAL_SCENE_SEED + i, whatever the training seed, so runs of different seeds are scored on the same scenes and
# differ only in their policy (and its sampling noise, seeded with the training seed). Source demos are recorded
# from seeds 0, 1, ..., far below, so no evaluation scene is a source demo's scene.
EVAL_SCENE_SEED = 10_000


def evaluate(policy: PolicyBase, task: str, variant: str, episodes: int, horizon: int = 0, seed: int = 0,
             obs_keys: tuple[str, ...] | None = None, perturb: str = "none", videos: int = 0,
             video_dir: Path | None = None, video_tag: str = "", batch: int = EVAL_BATCH,
             progress: bool = False, sample_seed: int | None = None) -> float:
    """Success rate of ``policy`` over ``episodes`` rollouts; see :func:`rollout_successes`."""
    if episodes < 1:
        return 0.0
    flags = rollout_successes(policy, task, variant, episodes, horizon, seed, obs_keys, perturb, videos, video_dir,
                              video_tag, batch, progress, sample_seed)
    return sum(flags) / episodes


@torch.no_grad()
def rollout_successes(policy: PolicyBase, task: str, variant: str, episodes: int, horizon: int = 0, seed: int = 0,
                      obs_keys: tuple[str, ...] | None = None, perturb: str = "none", videos: int = 0,
                      video_dir: Path | None = None, video_tag: str = "", batch: int = EVAL_BATCH,
                      progress: bool = False, sample_seed: int | None = None) -> list[bool]:
    """Whether each of ``episodes`` closed-loop rollouts succeeded (episode i reset with scene seed ``seed + i``;
    the trainer passes :data:`EVAL_SCENE_SEED`), in ``task``'s environment (:func:`mgtorch.envs.factory.make_env`:
    a two-arm task's is a ``BimanualEnv``, stepped with both arms' actions).

    Up to ``batch`` episodes run in lockstep, each in its own environment: one ``policy.act`` call on the stacked
    observations per control step, so a network's per-call cost is shared (the compact diffusion preset's chunk:
    67 ms for 50 rollouts against 7.8 ms for one, 6x less per rollout, on one core). An episode ends at success
    or at the horizon; the environments of ended episodes stop stepping, and their last observation keeps its
    place in the batch until the batch is done. Episode i is the same rollout whichever batch it runs in, up to
    the policy's sampling noise (drawn from one generator seeded with ``sample_seed``, None: ``seed``) and float
    rounding. Observations go to the policy's device; its actions come back to the CPU for the simulator.

    obs_keys: the low-dim keys the policy reads (None: its config's ``obs_keys``, else the task's ``obs_keys``).
    An image policy's environments render its cameras at its ``image_size`` (what it was trained on), and its
    ``act`` gets the dict of the low-dim vector and the frames; the environments' renderers are closed at the end.

    videos: the first N episodes are also rendered offscreen to ``video_dir/<tag>ep<i>_<success|fail>.mp4``;
    where no offscreen GL exists this says why once and rolls out without them. progress: a bar of ended
    episodes and successes so far.
    """
    if batch < 1:
        raise ConfigError(f"the evaluation batch must be >= 1, got {batch}")
    if episodes < 1:
        return []
    # the cameras an image policy reads (its config's), none for any other policy (scripted ones included)
    names = tuple(getattr(policy.cfg, "cameras", ()))
    cameras = {"cameras": names, "camera_size": policy.cfg.image_size} if names else {}
    envs = [make_env(task, variant, perturb=perturb, **cameras) for _ in range(min(batch, episodes))]
    try:
        return run_rollouts(policy, envs, episodes, horizon, seed, obs_keys, videos, video_dir, video_tag, progress,
                            sample_seed)
    finally:
        for env in envs:
            env.close()


@torch.no_grad()
def run_rollouts(policy: PolicyBase, envs: list[ManipulationEnv], episodes: int, horizon: int = 0, seed: int = 0,
                 obs_keys: tuple[str, ...] | None = None, videos: int = 0, video_dir: Path | None = None,
                 video_tag: str = "", progress: bool = False, sample_seed: int | None = None) -> list[bool]:
    """:func:`rollout_successes` in the given environments of one task, ``len(envs)`` episodes in lockstep. Each
    environment is left where its last episode ended (its success flag is the task's predicate there)."""
    task, variant = envs[0].task.name, envs[0].variant
    horizon = horizon or envs[0].task.horizon
    if videos:
        ok, why = offscreen_available()
        if not ok:
            print(f"[mgtorch] videos skipped: no offscreen rendering here ({why})")
            videos = 0
    task_keys = envs[0].task.proprio_keys if getattr(policy.cfg, "cameras", ()) else envs[0].task.obs_keys
    obs_keys = tuple(obs_keys or getattr(policy.cfg, "obs_keys", ()) or task_keys)
    action_space = policy.cfg.action_space
    width = action_width(action_space, len(controllers(envs[0])))
    if policy.action_dim != width:
        raise ConfigError(f"the policy gives {policy.action_dim}-dim actions but {task} {variant} takes {width}-dim "
                          f"ones ({action_space}): roll it out in the task it was trained on (task=<name>)")
    batch = len(envs)
    was_training = policy.training
    policy.eval()
    device = _device(policy)
    generator = torch.Generator(device=device).manual_seed(seed if sample_seed is None else sample_seed)
    flags: list[bool] = []
    bar = tqdm(total=episodes, desc=f"rollouts {task} {variant}", unit="ep", leave=False, disable=not progress)
    for first in range(0, episodes, batch):
        ids = list(range(first, min(first + batch, episodes)))
        obs = [env.reset(seed=seed + i) for env, i in zip(envs, ids, strict=False)]
        dim = obs_vector(obs[0], obs_keys).shape[-1]
        if dim != policy.obs_dim:
            raise ConfigError(f"the policy takes {policy.obs_dim}-dim observations but {task} {variant} gives "
                              f"{dim}-dim ones: roll it out in the task it was trained on (task=<name>)")
        policy.reset()
        writers = {j: VideoWriter(video_dir / f"{video_tag}ep{i}.mp4", envs[j])
                   for j, i in enumerate(ids) if i < videos and video_dir}
        success = [False] * len(ids)
        running = [True] * len(ids)
        for _ in range(horizon):
            x = policy_input(obs, obs_keys, tuple(envs[0].cfg.cameras), device)
            actions = policy.act(x, generator=generator).cpu().numpy().astype(np.float64)
            for j in range(len(ids)):
                if not running[j]:
                    continue
                if j in writers:
                    writers[j].capture(envs[j])
                obs[j], _, done, info = step_env(envs[j], actions[j], action_space)
                if info.get("success"):
                    success[j] = True
                running[j] = not (success[j] or done)
                if not running[j]:
                    bar.update(1)
                    bar.set_postfix(success=sum(flags) + sum(success))
            if not any(running):
                break
        bar.update(running.count(True))  # those that reached the horizon
        for j, writer in writers.items():
            writer.capture(envs[j])
            path = writer.close()
            os.replace(path, path.with_name(f"{path.stem}_{'success' if success[j] else 'fail'}.mp4"))
        flags.extend(success)
    bar.close()
    policy.train(was_training)
    return flags


def policy_input(obs: list[dict[str, np.ndarray]], obs_keys: tuple[str, ...], cameras: tuple[str, ...],
                 device: torch.device) -> Observation:
    """What ``policy.act`` takes for a batch of environment observations: the low-dim vectors ``[B, D]``, and with
    ``cameras`` the dict of them (``"obs"``) and each camera's uint8 frames ``[B, H, W, 3]``."""
    x = torch.from_numpy(np.stack([obs_vector(o, obs_keys) for o in obs])).to(device)
    if not cameras:
        return x
    frames = {key: torch.from_numpy(np.stack([o[key] for o in obs])).to(device) for key in image_keys(cameras)}
    return {"obs": x, **frames}


VALID_BATCHES = 10  # validation loss over at most this many batches of held-out windows


def validation_windows(dataset: SequenceDataset, batch_size: int) -> list[list[int]]:
    """Batches of window indices for the validation loss: all windows, or ``VALID_BATCHES * batch_size`` of
    them evenly spaced over the split; the same ones at every evaluation."""
    n = min(len(dataset), VALID_BATCHES * batch_size)
    picked = np.linspace(0, len(dataset) - 1, n).round().astype(int).tolist()
    return [picked[i : i + batch_size] for i in range(0, n, batch_size)]


@torch.no_grad()
def validation_loss(policy: PolicyBase, dataset: SequenceDataset, batches: list[list[int]], seed: int,
                    precision: str = "fp32") -> float:
    """Mean training loss over held-out windows, the policy in eval mode. Losses that draw noise (diffusion's
    timesteps and noise) draw it from the torch RNG reseeded with ``seed``, inside ``fork_rng`` so the training
    stream is untouched (a resumed run stays bit-identical)."""
    was_training = policy.training
    policy.eval()
    total, count = 0.0, 0
    device = _device(policy)
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(seed)  # seeds the CUDA generators too
        for indices in batches:
            batch = to_device(dataset.batch(indices), device)
            with autocast(precision, device.type):
                loss = policy.compute_loss(batch)["loss"].float()
            total += float(loss) * len(indices)
            count += len(indices)
    policy.train(was_training)
    return total / count


def _device(policy: PolicyBase) -> torch.device:
    """The device the policy's weights live on (the trainer moves the whole module there); the CPU for a policy
    without any (a scripted one)."""
    tensor = next(iter(policy.parameters()), None)
    if tensor is None:
        tensor = next(iter(policy.buffers()), None)
    return tensor.device if tensor is not None else torch.device("cpu")


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    """``batch``'s tensors on ``device`` (the same tensors when they are there already)."""
    return {k: v.to(device) for k, v in batch.items()}
