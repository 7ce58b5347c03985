"""Fixtures shared by the training and evaluation tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from mgtorch.demos.record import record_source_demos


@pytest.fixture(scope="session")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three scripted Stack D0 source demos (reset seeds 0, 1, 2)."""
    path = tmp_path_factory.mktemp("data") / "src.hdf5"
    record_source_demos("stack", "D0", 3, path, progress=False)
    return path
