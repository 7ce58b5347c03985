"""Shared glue for the Hydra entry points: typed config conversion and user-facing error reporting."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from mgtorch.errors import ConfigError, MGTorchError

T = TypeVar("T")


def _check_keys(node: Any, cls: type, where: str) -> None:
    """Reject keys the schema does not declare (Hydra's `+key=value` would otherwise slip through)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in node:
        if key not in fields:
            raise ConfigError(f"unknown config key {where}{key!r}; valid keys here: {sorted(fields)}")
        sub = node[key]
        ftype = fields[key].type
        sub_cls = ftype if isinstance(ftype, type) else _SCHEMAS.get(str(ftype))
        if isinstance(sub, DictConfig) and sub_cls is not None and dataclasses.is_dataclass(sub_cls):
            _check_keys(sub, sub_cls, f"{where}{key}.")


_SCHEMAS: dict[str, type] = {}


def register_schema(*classes: type) -> None:
    """Name the nested dataclasses of a schema (annotations are strings under `from __future__`)."""
    for c in classes:
        _SCHEMAS[c.__name__] = c


def to_typed(cfg: DictConfig, cls: type[T]) -> T:
    """The composed config as its dataclass (runs `__post_init__` validation); unknown keys are errors."""
    _check_keys(cfg, cls, "")
    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, cls):
        raise MGTorchError(f"config did not resolve to {cls.__name__}")
    return obj


def run_cli(fn: Callable[[], Any]) -> Any:
    """Run `fn`; a user error prints one clear line and exits with status 2 instead of a traceback.

    Ctrl-C prints what the run kept and how to continue (a `mgtorch.runs.RunInterrupted`'s message) once and
    exits with status 130, the shell's code for SIGINT, with no traceback.
    """
    try:
        return fn()
    except (MGTorchError, OmegaConfBaseException) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt as e:
        print(f"\n[mgtorch] {str(e) or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
