"""The task registry: a plain dict filled by the `@register_task` decorator in each task module."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable

from mgtorch.envs.task import Task
from mgtorch.errors import UnknownNameError

TASKS: dict[str, type[Task]] = {}


def register_task(name: str) -> Callable[[type[Task]], type[Task]]:
    """Class decorator: make a Task subclass available under `name`."""

    def deco(cls: type[Task]) -> type[Task]:
        if name in TASKS and TASKS[name] is not cls:
            raise ValueError(f"task {name!r} is registered twice")
        cls.name = name
        TASKS[name] = cls
        return cls

    return deco


def _import_task_modules() -> None:
    import mgtorch.envs.tasks as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f"{pkg.__name__}.{info.name}")


def get_task(name: str, variant: str | None = None) -> Task:
    """Instantiate the registered task `name`, checking `variant` if given."""
    _import_task_modules()
    if name not in TASKS:
        raise UnknownNameError(f"unknown task {name!r}; registered tasks: {sorted(TASKS)}")
    task = TASKS[name]()
    if variant is not None and variant not in task.variants:
        raise UnknownNameError(
            f"task {name!r} has no variant {variant!r}; its variants are {list(task.variants)}")
    return task


def task_names() -> list[str]:
    _import_task_modules()
    return sorted(TASKS)
