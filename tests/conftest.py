"""Fixtures shared by the test modules."""

from __future__ import annotations

from pathlib import Path

import pytest

from mgtorch.demos.bimanual import record_bimanual_sources
from mgtorch.demos.record import record_source_demos
from tests.sources import recorded_source


@pytest.fixture(scope="package")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three scripted Stack D0 source demos (reset seeds 0, 1, 2)."""
    path = tmp_path_factory.mktemp("data") / "src.hdf5"
    record_source_demos("stack", "D0", 3, path, progress=False)
    return path


@pytest.fixture(scope="package")
def stack_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small Stack D0 source file of tests/sources.py."""
    return recorded_source(tmp_path_factory, "stack")


@pytest.fixture(scope="package")
def square_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small Square D0 source file of tests/sources.py."""
    return recorded_source(tmp_path_factory, "square")


@pytest.fixture(scope="package")
def tray_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six scripted two-arm lift tray D0 source demos (seed 0)."""
    path = tmp_path_factory.mktemp("bimanual") / "tray.hdf5"
    record_bimanual_sources("two_arm_lift_tray", "D0", 6, path, progress=False)
    return path
