"""The one registry shape every pluggable kind uses (tasks, adapters, selection strategies, demonstrators,
policies): a name -> entry dict, whose lookup error names the choices.

Each registry is built once from a literal list of its entries, next to the imports of the modules that define
them (the shipped tasks in `mgtorch/envs/registry.py`, adaptation methods in `mgtorch/adapt/registry.py`,
policies in `models/registry.py`; selection strategies and demonstrators in the module that defines them):
importing a registry gives it full, and nothing fills it as a side effect of importing something else.
`register` adds an entry from outside (a task or policy of one's own)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TypeVar

from mgtorch.errors import UnknownNameError

T = TypeVar("T")


class Registry(dict[str, T]):
    """`what` names an entry in messages ("adaptation method"); `entries` are the shipped ones; `unknown` may
    replace the lookup message, with {name} and {choices} filled in."""

    def __init__(self, what: str, entries: Mapping[str, T] | None = None,
                 unknown: str = "unknown {what} {name!r}; choose one of {choices}") -> None:
        super().__init__()
        self.what, self.unknown = what, unknown
        for name, entry in (entries or {}).items():
            self.add(name, entry)

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: store the decorated object under `name` (twice with another object is an error)."""

        def deco(entry: T) -> T:
            self.add(name, entry)
            return entry

        return deco

    def add(self, name: str, entry: T) -> None:
        if name in self and self[name] is not entry:
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self[name] = entry

    def lookup(self, name: str) -> T:
        if name not in self:
            raise UnknownNameError(self.unknown.format(what=self.what, name=name, choices=sorted(self)))
        return self[name]

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self)
