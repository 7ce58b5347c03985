"""MuJoCo's own warnings, kept out of the user's working directory.

Without a handler MuJoCo appends every warning (e.g. "Nan, Inf or huge value in QACC at DOF 3. The simulation is
unstable. Time = 0.1000.") to ``MUJOCO_LOG.TXT`` in the current directory and prints it to stdout. With a warning
handler installed (``mujoco.set_mju_user_warning``) it calls the handler instead and writes no file. The
entry points install one: a run appends the warnings to a log in its own folder, everything else gets a Python
warning (:class:`MujocoWarning`). An unstable attempt is still detected by the environment (it raises
``SimulationError``); this module only decides where MuJoCo's text goes.
"""

from __future__ import annotations

import re
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import mujoco

LOG_NAME = "mujoco_warnings.log"
_routed = False  # whether this process has installed a handler (MuJoCo offers no way to read it back)
_TIME = re.compile(r"\s*Time = \S+")


class MujocoWarning(UserWarning):
    """A warning MuJoCo raised (an unstable step, a full contact buffer, ...)."""


def _to_python_warnings(message: str) -> None:
    # without the simulated time, repeats of one problem collapse under Python's default warning filter
    _safely(lambda: warnings.warn(f"MuJoCo: {_TIME.sub('', message)}", MujocoWarning, stacklevel=1), message)


def _to_file(path: Path) -> Callable[[str], None]:
    def handler(message: str) -> None:
        def append() -> None:
            with open(path, "a") as f:  # one short append per warning: lines of concurrent workers do not mix
                f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")
        _safely(append, message)
    return handler


def _safely(emit: Callable[[], None], message: str) -> None:
    """Run ``emit``; an exception must not leave the handler: raised through MuJoCo's C code it aborts the
    process (e.g. under ``-W error``, or with the log's folder gone), so the message goes to stderr instead."""
    try:
        emit()
    except Exception:
        print(f"MuJoCo warning: {message}", file=sys.stderr)


def route_mujoco_warnings(log_path: Path | None = None) -> None:
    """From now on, in this process, MuJoCo's warnings go to ``log_path`` (appended) or, with None, to Python
    warnings; never to ``MUJOCO_LOG.TXT``."""
    global _routed
    mujoco.set_mju_user_warning(_to_python_warnings if log_path is None else _to_file(Path(log_path)))
    _routed = True


def ensure_mujoco_warnings_routed() -> None:
    """Route MuJoCo's warnings to Python warnings unless something in this process already chose a route
    (:func:`route_mujoco_warnings`). Every environment calls it, so code that builds one directly, outside the
    entry points, keeps ``MUJOCO_LOG.TXT`` out of its working directory too."""
    if not _routed:
        route_mujoco_warnings(None)


@contextmanager
def mujoco_warnings_to(log_path: Path) -> Iterator[None]:
    """MuJoCo's warnings go to ``log_path`` inside the block and to Python warnings after it."""
    route_mujoco_warnings(log_path)
    try:
        yield
    finally:
        route_mujoco_warnings(None)
