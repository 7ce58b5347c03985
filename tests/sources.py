"""Small scripted source files shared by the test modules (recorded once per pytest run)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mgtorch.demos.record import record_source_demos

NUM_SOURCES = {"stack": 4, "square": 3}


def recorded_source(tmp_path_factory: pytest.TempPathFactory, task: str) -> Path:
    """Small D0 source file of `task`, recorded once per pytest run (shared by the test modules)."""
    path = tmp_path_factory.getbasetemp() / "sources" / f"{task}_D0_{NUM_SOURCES[task]}.hdf5"
    if not path.exists():  # the writer renames into place, so an existing file is complete
        record_source_demos(task, "D0", NUM_SOURCES[task], path, seed=0, progress=False)
    return path
