"""The one registry shape every pluggable part uses (tasks, adapters, selection strategies, demonstrators,
policies): a name -> entry dict, filled by a decorator next to each entry, whose lookup error names the choices."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from mgtorch.errors import UnknownNameError

T = TypeVar("T")


class Registry(dict[str, T]):
    """`what` names an entry in messages ("adaptation method"); `unknown` may replace the lookup message, with
    {name} and {choices} filled in."""

    def __init__(self, what: str, unknown: str = "unknown {what} {name!r}; choose one of {choices}") -> None:
        super().__init__()
        self.what, self.unknown = what, unknown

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
