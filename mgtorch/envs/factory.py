"""`make_env`: the environment of any registered task, single-arm or two-arm."""

from __future__ import annotations

from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.bimanual.registry import is_bimanual


def make_env(task: str = "stack", variant: str = "D0", **kwargs: object) -> ManipulationEnv:
    """Build the environment of a registered task: a `BimanualEnv` for a two-arm task (its own registry,
    mgtorch/envs/bimanual/registry.py), else a `ManipulationEnv`. kwargs: `EnvConfig` fields."""
    env_class = BimanualEnv if is_bimanual(task) else ManipulationEnv
    return env_class(task=task, variant=variant, **kwargs)  # an unknown option is named
