"""What a two-arm task declares: per arm, an ordered list of subtasks, each with its DexMimicGen type.

Types (DexMimicGen, shared/REFERENCE.md):
- parallel: the arm advances through its list on its own, with its own source segment and object transform;
- coordination: both arms carry a subtask of the same name and termination signal; they start it on the same
  control step (the one that gets there first holds its pose), use the same source demo and the same object
  transform, and execute the same source time window step for step (so their segments have equal length);
- sequential: the subtask starts only once the other arm has finished its subtask named by `after`; until then
  the arm holds its pose.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from mgtorch.envs.task import SubtaskSpec, Task
from mgtorch.errors import ConfigError

SUBTASK_TYPES = ("parallel", "coordination", "sequential")
NUM_ARMS = 2
# both arms' proprioception as robosuite names it (robot0's first), then the task's object state
TWO_ARM_PROPRIO_KEYS = tuple(f"robot{a}_{k}" for a in range(NUM_ARMS) for k in ("eef_pos", "eef_quat", "gripper_qpos"))
TWO_ARM_OBS_KEYS = (*TWO_ARM_PROPRIO_KEYS, "object")


@dataclass(frozen=True)
class ArmSubtask(SubtaskSpec):
    """A `SubtaskSpec` of one arm, with its type and, for a sequential one, the other arm's subtask it waits for."""

    kind: str = "parallel"
    after: str | None = None


class BimanualTask(Task):
    """Base class of the two-arm tasks. `arm_subtasks[a]` is arm a's list; `subtasks` (the single-arm field) stays
    empty. Signals from `subtask_signals` are shared by the arms; each subtask names its own."""

    arm_subtasks: tuple[tuple[ArmSubtask, ...], tuple[ArmSubtask, ...]] = ((), ())
    obs_keys = TWO_ARM_OBS_KEYS
    proprio_keys = TWO_ARM_PROPRIO_KEYS

    def check_subtasks(self) -> None:
        """ConfigError unless the declared types are consistent (see the module docstring)."""
        lists = self.arm_subtasks
        if len(lists) != NUM_ARMS or not all(lists):
            raise ConfigError(f"task {self.name!r}: arm_subtasks must hold one non-empty list per arm")
        for a, specs in enumerate(lists):
            other = {s.name: s for s in lists[1 - a]}
            for s in specs:
                if s.kind not in SUBTASK_TYPES:
                    raise ConfigError(f"task {self.name!r}: subtask {s.name!r} has type {s.kind!r}; choose one of "
                                      f"{SUBTASK_TYPES}")
                if s.kind == "coordination" and (s.name not in other or other[s.name].kind != "coordination"
                                                 or other[s.name].term_signal != s.term_signal
                                                 or other[s.name].object_ref != s.object_ref):
                    raise ConfigError(f"task {self.name!r}: coordination subtask {s.name!r} of arm {a} needs a "
                                      f"coordination subtask of the same name, signal and object in the other arm")
                if s.kind == "sequential" and s.after not in other:
                    raise ConfigError(f"task {self.name!r}: sequential subtask {s.name!r} of arm {a} waits for "
                                      f"{s.after!r}, which arm {1 - a} does not have")
            coordinated = [s.name for s in specs if s.kind == "coordination"]
            if coordinated != [s.name for s in lists[1 - a] if s.kind == "coordination"]:
                raise ConfigError(f"task {self.name!r}: both arms must list their coordination subtasks in the "
                                  f"same order")


def all_parallel(arm_subtasks: tuple[tuple[ArmSubtask, ...], ...]) -> tuple[tuple[ArmSubtask, ...], ...]:
    """The same lists with every subtask parallel (the ablation of the declared types)."""
    return tuple(tuple(replace(s, kind="parallel", after=None) for s in specs) for specs in arm_subtasks)
