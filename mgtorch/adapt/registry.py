"""The adaptation methods `adapt=` chooses from, listed once (mgtorch/registry.py)."""

from __future__ import annotations

from mgtorch.adapt import dmp_adapter, replay, transform
from mgtorch.adapt.base import Adapter
from mgtorch.datagen.config import AdaptConfig
from mgtorch.registry import Registry

ADAPTERS: Registry[type[Adapter]] = Registry("adaptation method", {
    "dmp": dmp_adapter.DMPAdapter,
    "replay": replay.ReplayAdapter,
    "transform": transform.TransformAdapter,
})
register_adapter = ADAPTERS.register


def adapter_names() -> list[str]:
    """Every registered adaptation method."""
    return ADAPTERS.names()


def get_adapter(name: str, **kwargs: object) -> Adapter:
    """The adapter `name`, built with `kwargs` (e.g. ``frame="world"`` for dmp)."""
    return ADAPTERS.lookup(name)(**kwargs)


def adapter_from_config(cfg: AdaptConfig) -> Adapter:
    """The adapter of a generation config's `adapt` group, with its options (`adapt.frame` for dmp)."""
    return ADAPTERS.lookup(cfg.name).from_config(cfg)
