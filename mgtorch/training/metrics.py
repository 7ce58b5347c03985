"""Metric records of a training run: one JSON line each in ``metrics.jsonl``, mirrored to wandb when enabled.

A record is ``{"step", "loss", "lr", ["valid_loss", "success_rate"], "time_s"}``; a non-finite value is written as
``null`` (each line stays standard JSON). On resume the file is appended to; records of steps it already holds (a
run killed after its last checkpoint logged a few more) are not written again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mgtorch.errors import ConfigError
from mgtorch.runs import json_text

WANDB_MODES = ("disabled", "offline", "online")


def logged_steps(path: Path) -> int:
    """The last step recorded in ``path`` (0 if none); drops a line left half-written by a kill."""
    if not path.is_file():
        return 0
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
        with open(path, "r+") as f:
            f.truncate(len(text.encode()))
    lines = text.splitlines()
    return int(json.loads(lines[-1])["step"]) if lines else 0


def start_wandb(mode: str, out: Path, name: str, group: str, config: dict[str, Any], run_id: str | None) -> Any:
    """A wandb run writing below ``out/wandb`` (project "mgtorch"), or None for ``mode="disabled"``.

    ``run_id`` continues an earlier run (resume): offline, wandb writes a second run folder with the same id,
    which ``wandb sync`` merges.
    """
    if mode not in WANDB_MODES:
        raise ConfigError(f"wandb must be one of {list(WANDB_MODES)}, got {mode!r}")
    if mode == "disabled":
        return None
    try:
        import wandb
    except ImportError as error:
        raise ConfigError('wandb logging needs the wandb package: pip install "wandb>=0.18,<1" (or wandb=disabled)'
                          ) from error
    offline = mode == "offline"
    settings = wandb.Settings(mode=mode, silent=True, console="off", save_code=False, disable_git=offline,
                              x_disable_stats=offline)
    # The process-wide settings too: wandb's telemetry thread reads those, not init's, and would otherwise
    # contact the server from an offline run.
    wandb.setup(settings=settings)
    try:
        return wandb.init(project="mgtorch", dir=str(out), name=name, group=group, config=config, id=run_id,
                          resume="allow" if run_id else None, settings=settings)
    except wandb.errors.Error as error:
        raise ConfigError(f"wandb={mode} could not start a run ({error}); log in with `wandb login`, or pass "
                          f"wandb=offline (upload later with `wandb sync`) or wandb=disabled") from error


class MetricLog:
    """Appends records to ``path`` (flushed per line) and to ``wandb_run`` (None: file only)."""

    def __init__(self, path: Path, resume: bool, wandb_run: Any = None) -> None:
        self.path = path
        self.skip_through = logged_steps(path) if resume else 0
        self.file = open(path, "a" if resume else "w")
        self.wandb_run = wandb_run

    def log(self, record: dict[str, Any]) -> None:
        if record["step"] <= self.skip_through:
            return
        self.file.write(json_text(record) + "\n")
        self.file.flush()
        if self.wandb_run is not None:
            self.wandb_run.log({k: v for k, v in record.items() if k != "step"}, step=record["step"])

    def close(self, summary: dict[str, Any] | None = None, failed: bool = False) -> None:
        """Close the file; ``summary`` (plain values) goes to the wandb run's summary before it finishes."""
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()
        if self.wandb_run is not None:
            for key, value in (summary or {}).items():
                self.wandb_run.summary[key] = value
            self.wandb_run.finish(exit_code=1 if failed else 0)
