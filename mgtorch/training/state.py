"""Exact training resume: the seeded batch order and the state a checkpoint carries beyond the weights.

The batch order is a pure function of ``(seed, step)``: epoch ``e`` visits the windows in the permutation drawn
from a generator seeded with ``(seed, e)``, cut into batches. A resumed run recomputes its epoch from the step and
skips the batches already consumed, so no DataLoader position has to be stored.

The training state (optimiser, LR scheduler, step, best success rate, RNG states, the settings that must not
change) travels inside ``last.pt`` under ``extra["train_state"]``: one file, written atomically, so weights and
state cannot come from different steps, and ``load_policy`` still reads the file as a plain policy checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mgtorch.errors import ConfigError
from models.checkpoint import CheckpointError


@dataclass
class Progress:
    """Where a run stands; stored in the checkpoint as a dict."""

    step: int = 0
    loss: float = math.nan
    best_rate: float = -1.0  # -1: no evaluation yet
    last_rate: float | None = None
    valid_loss: float | None = None  # at the last evaluation; None without held-out demos
    elapsed_s: float = 0.0  # training wall time so far, over the run and every resume of it
    wandb_id: str | None = None


def batches_per_epoch(n: int, batch_size: int) -> int:
    """Batches in one epoch of ``n`` windows: the short last batch is dropped unless it is the only one."""
    return n // batch_size if n > batch_size else 1


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int) -> list[list[int]]:
    """Window indices of every batch of ``epoch``: a permutation of ``range(n)`` seeded by ``(seed, epoch)``."""
    state = np.random.SeedSequence([seed, epoch]).generate_state(1, np.uint64)[0]
    order = torch.randperm(n, generator=torch.Generator().manual_seed(int(state))).tolist()
    return [order[i * batch_size : (i + 1) * batch_size] for i in range(batches_per_epoch(n, batch_size))]


def rng_state() -> dict[str, Any]:
    """The global torch (CPU, and CUDA once used) / numpy / Python RNG states as tensors and plain values
    (loadable with weights_only)."""
    _, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss),
                  "cached_gaussian": float(cached)},
        "python": [version, list(internal), gauss_next],
        # a run on a GPU draws diffusion's training noise from the CUDA generators
        **({"cuda": torch.cuda.get_rng_state_all()} if torch.cuda.is_available() and torch.cuda.is_initialized()
           else {}),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))
    if "cuda" in state and torch.cuda.is_available() and len(state["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(state["cuda"])


def fingerprint(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` as plain JSON values (tuples become lists), so a stored copy compares equal to a new one."""
    return json.loads(json.dumps(settings))


def check_same_run(stored: dict[str, Any], current: dict[str, Any], path: Path) -> None:
    """Raise :class:`ConfigError` naming every setting that differs between a checkpoint and this run."""
    diffs = []
    for key in sorted(set(stored) | set(current)):
        a, b = stored.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            diffs += [f"{key}.{k}: {a.get(k)!r} there, {b.get(k)!r} here"
                      for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        elif a != b:
            diffs.append(f"{key}: {a!r} there, {b!r} here")
    if diffs:
        raise ConfigError(f"cannot resume from {path}: it was trained with other settings ({'; '.join(diffs)}); "
                          f"resume with the settings it was started with, or pass another out= for a new run")


def read_checkpoint(path: str | os.PathLike[str]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """``(policy state_dict, train_state)`` of a ``last.pt`` written by the trainer."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise CheckpointError(f"cannot read checkpoint {path} ({error}); delete it or pass another out=") from error
    state = payload.get("extra", {}).get("train_state") if isinstance(payload, dict) else None
    if state is None:
        raise CheckpointError(f"{path} holds no training state (not written by this trainer's train()); "
                              f"it cannot be resumed; pass another out= for a new run")
    return payload["state_dict"], state
