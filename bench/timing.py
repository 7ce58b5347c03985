"""Timing helpers shared by the micro-benchmarks (run as ``python bench/<name>.py``, so ``bench/`` is on the path)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch


def timed(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median CPU seconds of this thread over ``repeats`` calls of ``fn``, after ``warmup`` calls. CPU time,
    not wall time, so other processes on a shared host change it less."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.thread_time()
        fn()
        times.append(time.thread_time() - t)
    return statistics.median(times)


def train_step(forward: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, bf16: bool) -> Callable[[], None]:
    """Forward under bf16 autocast when ``bf16`` (as ``train.py precision=bf16``), then backward of the sum."""
    def run() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            y = forward(x)
        y.float().sum().backward()
    return run
