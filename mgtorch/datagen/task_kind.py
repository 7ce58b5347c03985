"""What generation needs that differs between single-arm and two-arm tasks, looked up by task name: the registry,
the environment, the source loader, the attempt, the source recorder. The runner (mgtorch/datagen/runner.py) asks
`task_kind(name)` once and uses the same job machinery (workers, resume, stats, files) for both."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mgtorch.errors import ConfigError


@dataclass(frozen=True)
class TaskKind:
    name: str  # "single-arm" | "two-arm"
    get_task: Callable[..., Any]  # (name, variant) -> Task
    env_class: type  # ManipulationEnv or BimanualEnv
    load_sources: Callable[..., list]  # (path, task) -> sources
    generate_attempt: Callable[..., Any]  # (env, sources, adapter, datagen cfg, rng, record) -> AttemptResult
    record_sources: Callable[..., Any]  # record_source_demos' signature
    check_demonstrator: Callable[[str, str], object]  # (task, style): the task's demonstrator, else an error


def task_kind(name: str) -> TaskKind:
    from mgtorch.envs.bimanual.registry import is_bimanual

    if is_bimanual(name):
        return _two_arm()
    return _single_arm()


def _single_arm() -> TaskKind:
    from mgtorch.datagen.generator import generate_attempt
    from mgtorch.datagen.source import load_source_demos
    from mgtorch.demos.record import record_source_demos
    from mgtorch.demos.scripted import demonstrator
    from mgtorch.envs.base import ManipulationEnv
    from mgtorch.envs.registry import get_task

    return TaskKind("single-arm", get_task, ManipulationEnv, load_source_demos, generate_attempt,
                    record_source_demos, demonstrator)


def _two_arm() -> TaskKind:
    from mgtorch.datagen.bimanual import generate_bimanual_attempt
    from mgtorch.datagen.bimanual_source import load_bimanual_sources
    from mgtorch.demos.bimanual import record_bimanual_sources
    from mgtorch.demos.bimanual_scripts import get_two_arm_script
    from mgtorch.envs.bimanual.env import BimanualEnv
    from mgtorch.envs.bimanual.registry import get_bimanual_task

    def check(task: str, style: str) -> object:
        if style != "clean":
            raise ConfigError(f"source_style={style!r}: two-arm task {task!r} has only the clean demonstrator")
        return get_two_arm_script(task)

    def record(task: str, variant: str, num_demos: int, path: Any, seed: int = 0, max_attempts: int | None = None,
               progress: bool = True, success_hold_steps: int = 10, style: str = "clean") -> Any:
        check(task, style)
        return record_bimanual_sources(task, variant, num_demos, path, seed, max_attempts, progress,
                                       success_hold_steps)

    return TaskKind("two-arm", get_bimanual_task, BimanualEnv, load_bimanual_sources, generate_bimanual_attempt,
                    record, check)
