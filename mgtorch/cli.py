"""Shared glue for the Hydra entry points: typed config conversion and user-facing error reporting."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from mgtorch.errors import MGTorchError

T = TypeVar("T")


def to_typed(cfg: DictConfig, cls: type[T]) -> T:
    """The composed config as its dataclass (runs `__post_init__` validation)."""
    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, cls):
        raise MGTorchError(f"config did not resolve to {cls.__name__}")
    return obj


def run_cli(fn: Callable[[], Any]) -> Any:
    """Run `fn`; a user error prints one clear line and exits with status 2 instead of a traceback."""
    try:
        return fn()
    except (MGTorchError, OmegaConfBaseException) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
