"""Policy checkpoints: one file with the registry name, the config (as a dict), sizes, weights and extras.

``load_policy`` rebuilds the policy from the stored config alone, so a checkpoint can be rolled out without
the training config. The state_dict holds the normalisers (and EMA weights for diffusion).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from mgtorch.errors import MGTorchError
from models.base import PolicyBase, PolicyConfig
from models.registry import make_policy

FORMAT_VERSION = 1


class CheckpointError(MGTorchError):
    """A checkpoint file is missing, unreadable or written by an incompatible version."""


def save_policy(
    path: str | os.PathLike[str],
    name: str,
    cfg: PolicyConfig,
    policy: PolicyBase,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``policy`` atomically (temporary file in the same folder, then ``os.replace``).

    ``extra`` (epoch, metrics, ...) must hold plain Python values and tensors, so the file loads with
    ``torch.load(weights_only=True)``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "name": name,
        "config": dataclasses.asdict(cfg),
        "obs_dim": policy.obs_dim,
        "action_dim": policy.action_dim,
        "state_dict": policy.state_dict(),
        "extra": dict(extra or {}),
    }
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_policy(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> tuple[PolicyBase, dict[str, Any]]:
    """Rebuild the policy stored at ``path``; returns ``(policy, meta)``, meta = all but the weights."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; pass the path of a file written by save_policy")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:
        raise CheckpointError(f"cannot read checkpoint {path} ({error}); is it a save_policy file?") from error
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} is not a policy checkpoint of format version {FORMAT_VERSION}")
    policy = make_policy(payload["name"], payload["config"], payload["obs_dim"], payload["action_dim"])
    policy.load_state_dict(payload["state_dict"])
    policy.to(map_location)
    policy.eval()
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    return policy, meta
