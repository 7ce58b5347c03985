"""What a generation run counts: each attempt's outcome as a worker sends it (`AttemptOutcome`), and the run's
counters (`Progress`, saved as progress.json after every consumed attempt, so `resume=true` continues from them)."""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

from mgtorch.data.robomimic_io import Episode
from mgtorch.datagen.validity import PhysicalValidity


class AttemptOutcome(NamedTuple):
    """What a worker sends back for one attempt (pickled across processes)."""

    attempt: int
    success: bool
    problematic: bool  # the simulator failed (SimulationError); `error` says how
    failed_subtask: str | None
    src_demo_indices: list[int]
    episode: Episode | None  # recorded when it is to be kept (a success, or any attempt with keep_failed)
    num_steps: int
    error: str
    validity: PhysicalValidity | None  # measured while it ran (physical_validity=true, kept successes)
    over_limits: tuple[str, ...] = ()  # a success not kept: the Franka limits it went past (reject_over_limits)
    abort_reason: str = ""  # ended before executing a segment (infeasible target, no transit found)


def problem_reason(error: str) -> str:
    """A problematic attempt's error without its step number and values ("simulation diverged at step 212 (...)"
    -> "simulation diverged (...)"), so that attempts that failed the same way count under one reason."""
    text = re.sub(r"\s*\bat (?:step|time|dof|DOF)\s+[-+\d.eE]+", "", error)
    text = re.sub(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])", "#", text)
    return " ".join(text.split()) or "unknown"


@dataclass
class Progress:
    """Where a generation run stands: its counters, saved as progress.json after every consumed attempt.

    (Not training's `mgtorch.training.state.Progress`: the two record different things and share only the rule
    that their file is replaced atomically.)"""

    next_attempt: int = 0
    num_success: int = 0
    num_failures: int = 0
    num_problematic: int = 0
    subtask_failures: dict[str, int] = field(default_factory=dict)
    problematic_reasons: dict[str, int] = field(default_factory=dict)  # problem_reason -> attempts
    num_over_limits: int = 0  # successes not kept for going past Franka's limits (reject_over_limits)
    over_limits: dict[str, int] = field(default_factory=dict)  # limit -> such attempts (one attempt: 1 or more)
    aborted: dict[str, int] = field(default_factory=dict)  # abort_reason -> failures ended before a segment ran
    # the kept demos' lengths (control steps) as exact integer sums: the file stays a few hundred bytes however long
    # the run (a list of every length made rewriting it after each attempt cost O(demos): 4 ms at 10 000 demos)
    length_sum: int = 0
    length_sq_sum: int = 0
    length_max: int = 0
    control_steps: int = 0  # of every attempt consumed (kept or not)
    wall_time: float = 0.0
    # of the first physical_validity.num_demos kept demos (a progress.json from before this field: none)
    physical_validity: PhysicalValidity = field(default_factory=PhysicalValidity)

    def __post_init__(self) -> None:
        if isinstance(self.physical_validity, dict):
            self.physical_validity = PhysicalValidity(**self.physical_validity)

    @classmethod
    def from_record(cls, record: dict) -> Progress:
        """The Progress a `record()` saved; a progress.json that lists every length (`lengths`, as earlier
        versions wrote it) is read into the sums."""
        record = dict(record)
        lengths = record.pop("lengths", None)
        prog = cls(**record)
        for n in lengths or ():
            prog.add_length(int(n))
        return prog

    def add_length(self, n: int) -> None:
        """Count one kept demo of n control steps."""
        self.length_sum += n
        self.length_sq_sum += n * n
        self.length_max = max(self.length_max, n)

    def length_stats(self) -> tuple[float, float, int]:
        """Mean, standard deviation (population, as np.std) and maximum of the kept demos' lengths; zeros without
        any. The variance is formed in exact integers, (n * sum(x^2) - sum(x)^2) / n^2, so it does not cancel."""
        n = self.num_success
        if n == 0:
            return 0.0, 0.0, 0
        return self.length_sum / n, math.sqrt(n * self.length_sq_sum - self.length_sum ** 2) / n, self.length_max

    def count(self, r: AttemptOutcome) -> None:
        """Count one consumed attempt (in attempt order)."""
        if r.success:
            self.num_success += 1
            self.add_length(r.num_steps)
            if r.validity is not None:
                self.physical_validity.merge(r.validity)
        elif r.over_limits:
            self.num_over_limits += 1
            for name in r.over_limits:
                self.over_limits[name] = self.over_limits.get(name, 0) + 1
        elif r.problematic:
            self.num_problematic += 1
            reason = problem_reason(r.error)
            self.problematic_reasons[reason] = self.problematic_reasons.get(reason, 0) + 1
        elif r.abort_reason:
            self.num_failures += 1
            self.aborted[r.abort_reason] = self.aborted.get(r.abort_reason, 0) + 1
        else:
            self.num_failures += 1
            key = r.failed_subtask or "unknown"
            self.subtask_failures[key] = self.subtask_failures.get(key, 0) + 1
        self.next_attempt = r.attempt + 1
        self.control_steps += r.num_steps

    def record(self) -> dict:
        """The JSON record `Progress.from_record` reads back; shallow (asdict would copy every field again)."""
        return {**vars(self), "physical_validity": asdict(self.physical_validity)}
