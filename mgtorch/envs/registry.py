"""The task registry: every shipped task, listed once.

Adding a task: a module in `mgtorch/envs/tasks/` with its `Task` subclass (its `name` set) and its MJCF beside
it, imported and listed below; a task of one's own can also be added with `@register_task("name")`.
"""

from __future__ import annotations

from collections.abc import Callable

from mgtorch.envs.task import Task
from mgtorch.envs.tasks import (
    coffee,
    nut_assembly,
    square,
    stack,
    stack_three,
    stack_wall,
    threading,
    three_piece_assembly,
)
from mgtorch.errors import UnknownNameError
from mgtorch.registry import Registry

TASKS: Registry[type[Task]] = Registry(
    "task", {task.name: task for task in (
        coffee.Coffee,
        nut_assembly.NutAssembly,
        square.Square,
        stack.Stack,
        stack_three.StackThree,
        stack_wall.StackWall,
        threading.Threading,
        three_piece_assembly.ThreePieceAssembly,
    )},
    unknown="unknown task {name!r}; registered tasks: {choices}")


def register_task(name: str) -> Callable[[type[Task]], type[Task]]:
    """Class decorator: make a Task subclass available under `name` (and set its `name`)."""

    def deco(cls: type[Task]) -> type[Task]:
        TASKS.add(name, cls)
        cls.name = name
        return cls

    return deco


def get_task(name: str, variant: str | None = None) -> Task:
    """Instantiate the registered task `name`, checking `variant` if given."""
    task = TASKS.lookup(name)()
    if variant is not None and variant not in task.variants:
        raise UnknownNameError(
            f"task {name!r} has no variant {variant!r}; its variants are {list(task.variants)}")
    return task


def lookup_task(name: str, variant: str | None = None) -> Task:
    """A registered task of either kind: a two-arm task's (mgtorch/envs/bimanual/registry.py, its own registry),
    else :func:`get_task`'s, whose error names the single-arm tasks."""
    from mgtorch.envs.bimanual.registry import get_bimanual_task, is_bimanual  # its tasks build on this package's

    return get_bimanual_task(name, variant) if is_bimanual(name) else get_task(name, variant)


def recorded_task(env_args: dict) -> tuple[str, int] | None:
    """(task, number of arms) of the registered task a file's ``env_args`` name: type ``mgtorch`` with a
    single-arm task (1) or ``mgtorch_bimanual`` with a two-arm one (2); None for any other record."""
    from mgtorch.envs.bimanual.registry import is_bimanual

    name, kind = env_args.get("env_name"), env_args.get("type")
    if not isinstance(name, str):
        return None
    if kind == "mgtorch" and name in TASKS:
        return name, 1
    if kind == "mgtorch_bimanual" and is_bimanual(name):
        return name, 2
    return None


def task_names() -> list[str]:
    return TASKS.names()
