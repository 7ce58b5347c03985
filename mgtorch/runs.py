"""Run folders, shared by generation (`generate.py`) and training (`train.py`).

- Default names: one rule says where a generated dataset lives, so `train.py` finds what `generate.py` wrote.
- Claiming: a run holds an exclusive lock on ``<out>/.lock`` for its whole life, taken before anything in the
  folder is opened for writing, so a second run into the same folder is refused instead of overwriting files the
  first one is writing. The lock is ``flock``'s: the kernel drops it when the holder exits, however it exits
  (``kill -9`` included), so a stale lock file never blocks a later run.
- JSON outputs: written atomically (a temporary file, then ``os.replace``) and always valid JSON: non-finite
  floats become ``null`` (``json.dumps`` would write the non-standard ``NaN`` / ``Infinity``).
- Interrupts: :class:`RunInterrupted` carries the sentence that says how to continue; `mgtorch.cli.run_cli`
  prints it once and exits with status 130.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mgtorch.errors import ConfigError

GENERATED_ROOT = Path("data/generated")
TRAINING_ROOT = Path("data/runs")
LOCK_NAME = ".lock"


# --- default names ----------------------------------------------------------------------------------------------
def dataset_name(task: str, variant: str, adapt: str, perturb: str = "none") -> str:
    """``<task>_<variant>_<adapt>[_<perturb>]``: the folder name of a generated dataset (and of its training runs)."""
    suffix = "" if perturb == "none" else f"_{perturb}"
    return f"{task}_{variant}_{adapt}{suffix}"


def generated_dir(task: str, variant: str, adapt: str, perturb: str = "none") -> Path:
    """Where `generate.py` writes by default, and so where `train.py` looks for ``demo.hdf5`` by default."""
    return GENERATED_ROOT / dataset_name(task, variant, adapt, perturb)


def training_dir(task: str, variant: str, adapt: str, perturb: str, policy: str, seed: int) -> Path:
    """Where `train.py` writes by default: ``data/runs/<dataset name>_<policy>_seed<seed>``."""
    return TRAINING_ROOT / f"{dataset_name(task, variant, adapt, perturb)}_{policy}_seed{seed}"


# --- claiming a folder ------------------------------------------------------------------------------------------
class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; the message says what was kept and how to continue."""


def _lock_owner(fd: int) -> str:
    """`` (pid N)`` as the holder wrote it into the lock file, or "" while it has not yet."""
    try:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    except OSError:
        return ""
    return f" (pid {text})" if text.isdigit() else ""


def _in_use(out: Path, fd: int, what: str) -> ConfigError:
    return ConfigError(f"{out} is in use by another process{_lock_owner(fd)} running a {what} there; wait for it "
                       f"to finish or choose another out=")


def _sign(fd: int) -> None:
    """Write this process's pid into a lock file it now holds, for the refusal messages of later runs."""
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)


@contextmanager
def claim_run_dir(out: Path, what: str) -> Iterator[Path]:
    """Create ``out`` if needed and hold it for this process until the block ends.

    what: the kind of run, for the messages ("generation", "training"). Raises :class:`ConfigError` when ``out``
    is a file, cannot be created or written, or another process holds it; nothing in ``out`` is touched then.
    """
    out = Path(out)
    check_run_dir(out, what)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except (FileExistsError, NotADirectoryError):  # a file where a parent folder should be
        blocker = next((p for p in out.parents if p.is_file()), out.parent)
        raise ConfigError(f"cannot create out={out}: {blocker} is a file, not a folder; choose another out= for "
                          f"the {what} run") from None
    except OSError as error:  # EACCES / EPERM (permissions), EROFS (read-only file system), ...
        raise ConfigError(f"cannot write to out={out} ({error.strerror}); choose a folder you can write to "
                          f"(out=...)") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # claimed between check_run_dir and here
            raise _in_use(out, fd, what) from None
        _sign(fd)
        yield out
    finally:
        os.close(fd)  # releases the lock; the file stays (deleting it would let two runs lock different files)


def check_run_dir(out: Path, what: str) -> None:
    """:func:`claim_run_dir`'s refusals, checked without creating or locking anything, so that a run whose out= can
    never be used fails at once rather than after minutes of preparation (recording source demos, say)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out={out} is a file, not a folder; choose another out= for the {what} run")
    blocker = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise ConfigError(f"cannot create out={out}: {blocker} is a file, not a folder; choose another out= for "
                          f"the {what} run")
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write to out={out} (Permission denied); choose a folder you can write to "
                          f"(out=...)")
    lock = out / LOCK_NAME
    if lock.is_file():
        fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # fails while a run holds it exclusively
        except BlockingIOError:
            raise _in_use(out, fd, what) from None
        finally:
            os.close(fd)


@contextmanager
def recording_lock(path: Path) -> Iterator[None]:
    """Hold ``path``'s recording lock (``.<name>.lock`` beside it) until the block ends, waiting for another
    process that holds it: runs that need the same missing file (source demos recorded on first use) record it
    once, one after the other, instead of writing it together. Check for the file again inside the block."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path.with_name(f".{path.name}.lock"), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"[mgtorch] another process{_lock_owner(fd)} is recording {path}; waiting for it", flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        _sign(fd)
        yield
    finally:
        os.close(fd)


# --- JSON -------------------------------------------------------------------------------------------------------
def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, +-inf, numpy's too) replaced by None, in dicts, lists and tuples."""
    if isinstance(obj, float):  # numpy.float64 is a float subclass
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if hasattr(obj, "dtype") and hasattr(obj, "item") and getattr(obj, "ndim", None) == 0:  # numpy / torch scalars
        return finite(obj.item())
    return obj


def json_text(obj: Any, indent: int | None = None) -> str:
    """Standard JSON for ``obj``: non-finite floats as null (see :func:`finite`), never ``NaN``."""
    return json.dumps(finite(obj), indent=indent, allow_nan=False)


def write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` atomically: a reader sees the old file or the new one, never a part."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: Path, obj: Any, indent: int | None = 2) -> None:
    """:func:`write_text` of :func:`json_text`; ``indent=None`` for files rewritten often (one line)."""
    write_text(path, json_text(obj, indent))
