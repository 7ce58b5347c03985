"""``train.py mode=eval``: roll a checkpoint out alone, in the task (single-arm or two-arm) and for the horizon it was
trained and scored with, unless the command line says otherwise."""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from pathlib import Path
from typing import Any

from mgtorch.envs.config import TaskConfig
from mgtorch.envs.registry import lookup_task
from mgtorch.mujoco_log import route_mujoco_warnings
from mgtorch.training.evaluation import EVAL_SCENE_SEED, evaluate
from mgtorch.training.precision import apply_threads, resolve_device
from mgtorch.training.trainer import TrainConfig
from models.checkpoint import load_policy


def checkpoint_task(cfg: TrainConfig, meta: dict[str, Any], explicit: Collection[str] = ()) -> TaskConfig:
    """The task a checkpoint is rolled out in: the one it was trained on (checkpoints record it), except what the
    command line sets (``explicit``: Hydra's override keys; ``task=...`` replaces it all, ``task.<field>=...``
    that field). A checkpoint from before tasks were recorded uses ``cfg.task``."""
    trained = meta.get("extra", {}).get("task")
    if not isinstance(trained, dict) or "task" in explicit:
        return cfg.task
    ours = dataclasses.asdict(cfg.task)
    known = {k: v for k, v in trained.items() if k in ours}
    return TaskConfig(**{**ours, **known, **{k: ours[k] for k in ours if f"task.{k}" in explicit}})


def checkpoint_horizon(cfg: TrainConfig, meta: dict[str, Any], explicit: Collection[str] = ()) -> int:
    """The rollout horizon for ``mode=eval``: the one the checkpoint was scored with (0: its task's), unless
    ``eval_horizon=`` is on the command line or the checkpoint predates recording it."""
    recorded = meta.get("extra", {}).get("eval_horizon")
    return cfg.eval_horizon if "eval_horizon" in explicit or not isinstance(recorded, int) else recorded


def evaluate_checkpoint(cfg: TrainConfig, explicit: Collection[str] = ()) -> dict[str, Any]:
    """Roll ``cfg.ckpt`` out alone, in :func:`checkpoint_task`'s task for :func:`checkpoint_horizon` steps, with the
    policy config fields the command line sets (``++policy.overrides.<field>=``, inference fields only)."""
    device = resolve_device(cfg.device)
    threads = apply_threads(cfg.threads)
    route_mujoco_warnings(None)  # not MUJOCO_LOG.TXT in the working directory
    policy, meta = load_policy(cfg.ckpt)
    policy.to(device)
    # ++policy.overrides.<field>= on the command line: act with another inference setting (e.g. DDIM steps)
    inference = {k: v for k, v in cfg.policy.overrides.items() if f"policy.overrides.{k}" in explicit}
    if inference:
        policy.set_inference(inference)
    task = checkpoint_task(cfg, meta, explicit)
    horizon = checkpoint_horizon(cfg, meta, explicit) or lookup_task(task.name, task.variant).horizon
    video_dir = Path(cfg.out) / "videos" if cfg.out else Path(cfg.ckpt).parent / "videos"
    rate = evaluate(policy, task.name, task.variant, max(1, cfg.eval_episodes), horizon, seed=EVAL_SCENE_SEED,
                    sample_seed=cfg.seed, perturb=task.perturb, videos=cfg.videos, video_dir=video_dir,
                    video_tag=f"{Path(cfg.ckpt).stem}_", progress=cfg.progress)
    result = {"ckpt": cfg.ckpt, "policy": meta["name"], "task": task.name, "variant": task.variant,
              "perturb": task.perturb, "episodes": max(1, cfg.eval_episodes), "eval_horizon": horizon,
              **({"inference": inference} if inference else {}), "device": str(device), "threads": threads,
              "success_rate": rate}
    if cfg.videos and video_dir.is_dir():
        result["videos"] = str(video_dir)
    return result
