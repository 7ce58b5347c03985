"""Train a registered policy on a generated dataset and evaluate it by closed-loop rollouts."""

from __future__ import annotations

import dataclasses
import math
import random
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from mgtorch.adapt.registry import adapter_names
from mgtorch.data.robomimic_io import list_demos, read_env_args
from mgtorch.envs.bimanual.registry import is_bimanual
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import ConfigError, DatasetError
from mgtorch.mujoco_log import LOG_NAME, mujoco_warnings_to
from mgtorch.runs import RunInterrupted, claim_run_dir, generated_dir, training_dir, write_json
from mgtorch.training.dataset import SequenceDataset, file_task, split_demos, task_obs_keys, task_proprio_keys
from mgtorch.training.evaluation import EVAL_SCENE_SEED, evaluate, to_device, validation_loss, validation_windows
from mgtorch.training.image_dataset import DEFAULT_IMAGE_MEMORY_GB, policy_dataset, with_image_size
from mgtorch.training.metrics import WANDB_MODES, MetricLog, start_wandb
from mgtorch.training.precision import DEVICES, PRECISIONS, apply_threads, autocast, resolve_device, resolve_precision
from mgtorch.training.state import (
    Progress,
    batches_per_epoch,
    check_same_run,
    epoch_batches,
    fingerprint,
    read_checkpoint,
    rng_state,
    set_rng_state,
)
from models.checkpoint import save_policy
from models.optim import lr_lambda, make_optimizer
from models.registry import get_spec, make_config, make_policy


@dataclass
class DataConfig:
    path: str = ""  # "" -> the file `python generate.py` writes for the task and adapt (TrainConfig.data_path)
    adapt: str = "transform"  # which generated dataset the default path names: transform | replay | dmp
    # image policies hold the file's camera frames (uint8) in memory: at most this many GB (10^9 bytes)
    image_memory_gb: float = DEFAULT_IMAGE_MEMORY_GB


@dataclass
class PolicySelect:
    name: str = "bc_rnn"
    overrides: dict[str, Any] = field(default_factory=dict)  # fields of the policy's config


@dataclass
class TrainConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    policy: PolicySelect = field(default_factory=PolicySelect)
    data: DataConfig = field(default_factory=DataConfig)
    mode: str = "train"  # train | eval
    ckpt: str = ""  # mode=eval: checkpoint to roll out
    steps: int = 2000
    batch_size: int = 64
    eval_every: int = 500  # validation loss and rollouts every N steps; 0: only at the end
    eval_episodes: int = 10
    eval_horizon: int = 0  # 0: the task's horizon
    seed: int = 0
    out: str = ""  # "" -> data/runs/<task>_<variant>_<data.adapt>[_<perturb>]_<policy>_seed<seed>
    resume: bool = False  # continue from <out>/last.pt
    ckpt_every: int = 500  # rewrite last.pt (weights + training state) every N steps; 0: only at the end
    log_every: int = 50  # a metrics record every N steps (and at every evaluation and the last step)
    wandb: str = "offline"  # disabled | offline | online
    videos: int = 0  # record the first N rollouts of each evaluation as MP4 (<out>/videos; needs offscreen GL)
    # auto | fp32 | bf16: bf16 runs the forward pass under torch.autocast (bfloat16 matmuls and convolutions, fp32
    # weights, optimiser and loss reductions), 2-2.8x faster on CPUs with AMX; auto picks bf16 where the device has
    # native bfloat16 (CPU: AMX / AVX512-BF16; CUDA: torch.cuda.is_bf16_supported) and fp32 elsewhere. Resume
    # compares what was asked (auto stays auto); summaries record the precision that ran.
    precision: str = "auto"
    device: str = "auto"  # auto | cpu | cuda; auto: CUDA where torch sees a GPU. Summaries record the one used
    # torch's CPU threads; 0: torch's default (one per core). 1 was the fastest for these small networks on a
    # 2-core machine (rollouts and batch collation run between the steps on the same cores)
    threads: int = 1
    progress: bool = True  # progress bars for training and rollouts (stderr)

    def __post_init__(self) -> None:
        if self.mode not in ("train", "eval"):
            raise ConfigError(f"mode must be train or eval, got {self.mode!r}")
        if self.mode == "eval" and not self.ckpt:
            raise ConfigError("mode=eval needs ckpt=<path to a .pt checkpoint>")
        for name, low in (("steps", 1), ("batch_size", 1), ("eval_every", 0), ("eval_episodes", 0),
                          ("eval_horizon", 0), ("seed", 0), ("ckpt_every", 0), ("log_every", 1), ("videos", 0),
                          ("threads", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        if not isinstance(self.resume, bool):
            raise ConfigError(f"resume must be true or false, got {self.resume!r}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"precision must be one of {list(PRECISIONS)}, got {self.precision!r}")
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {list(DEVICES)}, got {self.device!r}")
        if self.wandb not in WANDB_MODES:
            raise ConfigError(f"wandb must be one of {list(WANDB_MODES)}, got {self.wandb!r}")
        get_spec(self.policy.name)  # unknown policy fails at start-up
        if isinstance(self.data.image_memory_gb, bool) or not isinstance(self.data.image_memory_gb, int | float) \
                or self.data.image_memory_gb <= 0:
            raise ConfigError(f"data.image_memory_gb must be a number > 0, got {self.data.image_memory_gb!r}")
        if self.data.adapt not in adapter_names():
            raise ConfigError(f"data.adapt must be one of {adapter_names()} (which generated dataset to train on), "
                              f"got {self.data.adapt!r}")

    def data_path(self) -> Path:
        """``data.path``, else the ``demo.hdf5`` generate.py writes for this task and ``data.adapt``."""
        if self.data.path:
            return Path(self.data.path)
        return generated_dir(self.task.name, self.task.variant, self.data.adapt, self.task.perturb) / "demo.hdf5"

    def generate_command(self) -> str:
        """The generate.py command that writes :meth:`data_path`'s default file."""
        args = [f"task={self.task.name}", f"task.variant={self.task.variant}", f"adapt={self.data.adapt}"]
        if self.task.perturb != "none":
            args.append(f"task.perturb={self.task.perturb}")
        return "python generate.py " + " ".join(args)

    def out_dir(self) -> Path:
        if self.out:
            return Path(self.out)
        return training_dir(self.task.name, self.task.variant, self.data.adapt, self.task.perturb, self.policy.name,
                            self.seed)


def _bar_fields(progress: Progress) -> dict[str, str]:
    fields = {"loss": f"{progress.loss:.4g}"}
    if progress.valid_loss is not None:
        fields["valid"] = f"{progress.valid_loss:.4g}"
    if progress.last_rate is not None:
        fields["success"] = f"{progress.last_rate:.0%}"
        fields["best"] = f"{progress.best_rate:.0%}"
    return fields


def _run_settings(cfg: TrainConfig, pcfg: Any, asked_obs_keys: tuple[str, ...]) -> dict[str, Any]:
    """What a resumed run must share with the checkpoint (steps, evaluation, logging, device and threads may
    change). The precision as asked: ``auto`` resumes on a machine that resolves it otherwise; the obs keys as
    asked too, and left out when not set (the task's), as runs recorded them before the field existed."""
    policy_config = dataclasses.asdict(pcfg) | {"obs_keys": asked_obs_keys}
    if not asked_obs_keys:
        del policy_config["obs_keys"]
    return fingerprint({"task": dataclasses.asdict(cfg.task), "policy": cfg.policy.name,
                        "policy_config": policy_config, "data": str(cfg.data_path().resolve()),
                        "seed": cfg.seed, "batch_size": cfg.batch_size, "precision": cfg.precision})


def check_data_fits_task(path: Path, task: str) -> None:
    """ConfigError when the file's demos were recorded with another number of arms than ``task`` has (a two-arm
    file trained for a single-arm task, or the reverse), naming the task to pass."""
    recorded = file_task(read_env_args(path))
    if recorded is not None and is_bimanual(recorded) != is_bimanual(task):
        kinds = ("two-arm", "single-arm") if is_bimanual(recorded) else ("single-arm", "two-arm")
        raise ConfigError(f"{path} holds {kinds[0]} demos of {recorded} (its env_args), but task={task} is a "
                          f"{kinds[1]} task; pass task={recorded}")


def with_task_obs_keys(pcfg: Any, task: str) -> Any:
    """``pcfg`` with its ``obs_keys`` set to ``task``'s default where it names none: ``Task.obs_keys`` for a
    low-dim policy, ``Task.proprio_keys`` for an image policy (a config with ``cameras``)."""
    if pcfg.obs_keys:
        return pcfg
    keys = task_proprio_keys(task) if getattr(pcfg, "cameras", ()) else task_obs_keys(task)
    return dataclasses.replace(pcfg, obs_keys=keys)


# Stack D0, diffusion on demos that end at the first success: 8 actions per chunk held up, 4 collapsed
# (docs/results_history.md, "Compact vs published size")
MIN_ACTION_STEPS_WITHOUT_HOLD = 8


def warn_short_chunks_on_unheld_demos(attrs: dict[str, Any], pcfg: Any, path: Path) -> None:
    """Warn when a receding-horizon policy executing few actions per chunk trains on demos with no success hold.

    Such demos open the gripper on their last step only, and a plan replanned every few steps keeps pushing the
    release out of its executed part. Files that do not say their hold (imported ones) are left alone.
    """
    n_action_steps = getattr(pcfg, "n_action_steps", None)
    hold = attrs.get("success_hold_steps")
    if n_action_steps is None or hold is None or int(hold) > 0 or n_action_steps >= MIN_ACTION_STEPS_WITHOUT_HOLD:
        return
    warnings.warn(f"{path} was generated with datagen.success_hold_steps=0 (demos end at the first success) and "
                  f"the policy executes n_action_steps={n_action_steps} per chunk; on such data fewer than "
                  f"{MIN_ACTION_STEPS_WITHOUT_HOLD} collapsed in measured runs (docs/results_history.md). "
                  f"Regenerate with the default "
                  f"datagen.success_hold_steps=10, or set ++policy.overrides.n_action_steps="
                  f"{MIN_ACTION_STEPS_WITHOUT_HOLD}", UserWarning, stacklevel=2)


def train(cfg: TrainConfig, on_step: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train ``cfg.policy`` on the dataset; returns the summary also written to ``<out>/summary.json``.

    ``resume=true`` continues from ``<out>/last.pt`` (rewritten every ``ckpt_every`` steps with the training
    state, see :mod:`mgtorch.training.state`); a run resumed after a kill ends bit-identical to one that ran
    straight. ``on_step(step)`` runs after each step once its record and periodic checkpoint are written (tests
    raise from it to stop a run as a kill would). The run holds ``out`` for its whole life (a second run into it
    is refused, :func:`mgtorch.runs.claim_run_dir`); ``cfg.threads`` is set for the whole process. Ctrl-C raises
    :class:`mgtorch.runs.RunInterrupted` naming the step the last checkpoint holds.
    """
    device = resolve_device(cfg.device)  # device=cuda without a GPU fails here, before anything is written
    precision = resolve_precision(cfg.precision, device)
    threads = apply_threads(cfg.threads)
    data = cfg.data_path()
    if not data.is_file():
        command = "python generate.py task=<task>" if cfg.data.path else cfg.generate_command()
        fix = f"make it with `{command}` (or pass data.path=<file.hdf5>)"
        raise DatasetError(f"no dataset at {data}; {fix}")
    out = cfg.out_dir()
    with claim_run_dir(out, "training"), mujoco_warnings_to(out / LOG_NAME):
        return _train(cfg, out, device, precision, threads, on_step)


def _held_out(path: Path, pcfg: Any, memory_gb: float, progress: bool) -> SequenceDataset | None:
    """The held-out demos (the file's mask/valid, else the last 10%), or None, said once, where there are none (a
    file of one demo, an empty mask/valid); any other problem with them is the dataset's error."""
    if not split_demos(path, list_demos(path), "valid"):
        print(f"[mgtorch] no held-out demos: validation loss is off ({path} has a single demo or an empty "
              f"mask/valid)", file=sys.stderr)
        return None
    return policy_dataset(path, pcfg, "valid", memory_gb, progress)


def _train(cfg: TrainConfig, out: Path, device: torch.device, precision: str, threads: int,
           on_step: Callable[[int], None] | None) -> dict[str, Any]:
    """:func:`train`'s work once ``out`` is this process's, on ``device`` in the resolved ``precision``."""
    last_path, metrics_path = out / "last.pt", out / "metrics.jsonl"
    if not cfg.resume and (last_path.exists() or metrics_path.exists()):
        raise ConfigError(f"{out} already holds a training run; pass resume=true to continue it or choose "
                          f"another out=")
    resuming = cfg.resume and last_path.is_file()
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)
    check_data_fits_task(cfg.data_path(), cfg.task.name)
    pcfg = make_config(cfg.policy.name, dict(cfg.policy.overrides))
    asked_obs_keys = pcfg.obs_keys
    pcfg = with_task_obs_keys(pcfg, cfg.task.name)  # so the checkpoint names the keys it reads
    if getattr(pcfg, "cameras", ()):
        # image runs have always recorded the keys they read (robot0's before the task's default existed), so a
        # single-arm image run resumes with the settings it recorded
        asked_obs_keys = pcfg.obs_keys
    dataset = policy_dataset(cfg.data_path(), pcfg, "train", cfg.data.image_memory_gb, cfg.progress)
    pcfg = with_image_size(pcfg, dataset)  # an image policy's image_size 0: the file's frames
    budget_left = cfg.data.image_memory_gb - getattr(dataset, "frame_bytes", 0) / 1e9
    valid = _held_out(cfg.data_path(), pcfg, budget_left, cfg.progress)
    valid_batches = validation_windows(valid, cfg.batch_size) if valid is not None else []
    warn_short_chunks_on_unheld_demos(dataset.attrs, pcfg, cfg.data_path())
    policy = make_policy(cfg.policy.name, pcfg, dataset.obs_dim, dataset.action_dim)
    policy.fit_normalizers(*dataset.all_steps())
    policy.to(device).train()
    optimizer = make_optimizer(policy)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(pcfg, cfg.steps))
    settings = _run_settings(cfg, pcfg, asked_obs_keys)
    progress = Progress()
    if resuming:
        weights, state = read_checkpoint(last_path)
        check_same_run(state["settings"], settings, last_path)
        policy.load_state_dict(weights)
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        progress = Progress(**state["progress"])
        set_rng_state(state["rng"])
        print(f"[mgtorch] resuming {out} at step {progress.step}")
    adapt = str(dataset.attrs.get("adapt", ""))
    name = "_".join(p for p in (cfg.task.name, cfg.task.variant, adapt, cfg.policy.name) if p)  # wandb group
    wandb_config = {**dataclasses.asdict(cfg), "policy_config": dataclasses.asdict(pcfg), "adapt": adapt}
    wandb_run = None
    if progress.step < cfg.steps:  # a finished run resumed again has nothing to log
        wandb_run = start_wandb(cfg.wandb, out, f"{name}_seed{cfg.seed}", name, wandb_config, progress.wandb_id)
    if wandb_run is not None:
        progress.wandb_id = wandb_run.id
    log = MetricLog(metrics_path, resume=resuming, wandb_run=wandb_run)
    start, elapsed_before, first_step = time.time(), progress.elapsed_s, progress.step
    saved_step = first_step if resuming else None  # the step last.pt holds

    # so that mode=eval rolls a checkpoint out where, and for as long as, it was scored
    trained_on = {"task": dataclasses.asdict(cfg.task), "eval_horizon": cfg.eval_horizon}

    def save_last() -> None:
        nonlocal saved_step
        progress.elapsed_s = elapsed_before + time.time() - start
        state = {"settings": settings, "progress": dataclasses.asdict(progress), "optimizer": optimizer.state_dict(),
                 "scheduler": scheduler.state_dict(), "rng": rng_state()}
        save_policy(last_path, cfg.policy.name, pcfg, policy,
                    {"step": progress.step, "loss": progress.loss, "train_state": state, **trained_on})
        saved_step = progress.step

    n_batches = batches_per_epoch(len(dataset), cfg.batch_size)
    bar = tqdm(total=cfg.steps, initial=progress.step, desc=f"training {name} seed {cfg.seed}", unit="step",
               disable=not cfg.progress, dynamic_ncols=True)
    try:
        while progress.step < cfg.steps:
            epoch, done = divmod(progress.step, n_batches)
            for indices in epoch_batches(len(dataset), cfg.batch_size, cfg.seed, epoch)[done:]:
                # collated here, not by a DataLoader: each DataLoader iterator draws from the global RNG
                batch = to_device(dataset.batch(indices), device)
                with autocast(precision, device.type):
                    loss = policy.compute_loss(batch)["loss"].float()
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"loss became {loss.item()} at step {progress.step}")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                scheduler.step()
                policy.after_optimizer_step()
                progress.step += 1
                step = progress.step
                progress.loss = float(loss.item())
                record: dict[str, Any] = {"step": step, "loss": progress.loss, "lr": scheduler.get_last_lr()[0]}
                final = step >= cfg.steps
                evaluation = (cfg.eval_every and step % cfg.eval_every == 0) or final
                if evaluation and valid is not None:
                    progress.valid_loss = validation_loss(policy, valid, valid_batches, cfg.seed + 1, precision)
                    record["valid_loss"] = progress.valid_loss
                if cfg.eval_episodes and evaluation:
                    # the same scenes for every training seed (EVAL_SCENE_SEED + i); the seed drives the sampling
                    progress.last_rate = evaluate(policy, cfg.task.name, cfg.task.variant, cfg.eval_episodes,
                                                  cfg.eval_horizon, seed=EVAL_SCENE_SEED, sample_seed=cfg.seed,
                                                  perturb=cfg.task.perturb, videos=cfg.videos,
                                                  video_dir=out / "videos", video_tag=f"step{step}_",
                                                  progress=cfg.progress)
                    record["success_rate"] = progress.last_rate
                    if progress.last_rate > progress.best_rate:
                        progress.best_rate = progress.last_rate
                        save_policy(out / "best.pt", cfg.policy.name, pcfg, policy,
                                    {"step": step, "success_rate": progress.last_rate, **trained_on})
                if step % cfg.log_every == 0 or final or "success_rate" in record or "valid_loss" in record:
                    record["time_s"] = round(elapsed_before + time.time() - start, 2)
                    log.log(record)
                    bar.set_postfix(_bar_fields(progress), refresh=False)
                bar.update(1)
                if not final and cfg.ckpt_every and step % cfg.ckpt_every == 0:
                    save_last()
                if on_step is not None:
                    on_step(step)
                if final:
                    break
        if progress.step > first_step:
            save_last()
        if progress.best_rate < 0:  # no evaluation ran: best is last
            save_policy(out / "best.pt", cfg.policy.name, pcfg, policy,
                        {"step": progress.step, "loss": progress.loss, **trained_on})
    except BaseException as error:
        bar.close()
        log.close(failed=True)
        if isinstance(error, KeyboardInterrupt):  # the command line prints this, without a traceback
            kept = f"{last_path} holds step {saved_step}" if saved_step is not None else "no checkpoint was written yet"
            raise RunInterrupted(f"interrupted at step {progress.step} of {cfg.steps}; {kept}. Continue with the "
                                 f"same command plus resume=true") from None
        raise
    bar.close()
    best = progress.best_rate if progress.best_rate >= 0 else None
    summary = {"task": cfg.task.name, "variant": cfg.task.variant, "policy": cfg.policy.name, "adapt": adapt,
               "seed": cfg.seed, "steps": progress.step, "batch_size": cfg.batch_size, "precision": precision,
               "device": str(device), "threads": threads, "policy_config": dataclasses.asdict(pcfg),
               "loss": progress.loss, "valid_loss": progress.valid_loss,
               "loss_finite": math.isfinite(progress.loss), "success_rate": progress.last_rate,
               "best_success_rate": best, "eval_episodes": cfg.eval_episodes, "eval_horizon": cfg.eval_horizon,
               "wall_time_s": round(progress.elapsed_s, 2), "data": str(cfg.data_path()), "out": str(out),
               "last": str(last_path), "best": str(out / "best.pt")}
    write_json(out / "summary.json", summary)  # a NaN loss is written as null
    log.close({k: v for k, v in summary.items() if k in ("success_rate", "best_success_rate", "wall_time_s")})
    return summary
