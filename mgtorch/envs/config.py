"""Which task an entry point works on: the `task` group that generation, training and evaluation share."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TaskConfig:
    """A registered task (mgtorch/envs/registry.py), its reset-distribution variant and its perturbation
    (`none` or `dynamic`, EnvConfig.perturb); checked against the registry when an entry point starts."""

    name: str = "stack"
    variant: str = "D0"
    perturb: str = "none"
