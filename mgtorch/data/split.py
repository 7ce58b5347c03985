"""Train/validation split masks (``mask/train``, ``mask/valid``) as robomimic's ``split_train_val.py`` writes them.

robomimic 0.3.0's script sorts the demo names as strings (``demo_10`` before ``demo_2``), marks the first
``int(ratio * n)`` entries of a zero vector as validation, shuffles that vector with the global NumPy RNG seeded 0,
and stores both lists in that string order as ``np.array(names, dtype="S")``. :func:`split_train_valid` does the
same with its own ``RandomState(seed)``, so for ``seed=0`` it yields robomimic's split exactly, with one
exception: where ``int(ratio * n)`` is 0 but the file has two or more demos, robomimic holds out nothing and
this holds out one demo, so that a small file still has a validation set (mgtorch's trainer held out one
demo of such files before they carried masks, too).

``DatasetWriter`` writes this split when it closes; this module also splits an existing file::

    python -m mgtorch.data.split demo.hdf5 --ratio 0.1 --seed 0
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mgtorch.data.robomimic_format import PathLike, _data_group, _open, _sorted_demos, _write_masks
from mgtorch.errors import ConfigError, MGTorchError

DEFAULT_VALID_RATIO = 0.1
DEFAULT_SPLIT_SEED = 0  # robomimic's split_train_val.py calls np.random.seed(0)


def check_valid_ratio(valid_ratio: float) -> float:
    """Return ``valid_ratio`` as a float after checking it is in [0, 1)."""
    ratio = float(valid_ratio)
    if not 0.0 <= ratio < 1.0:
        raise ConfigError(f"the validation ratio must be in [0, 1) (e.g. 0.1 for 10%), got {valid_ratio!r}")
    return ratio


def split_train_valid(
    names: Sequence[str], valid_ratio: float = DEFAULT_VALID_RATIO, seed: int = DEFAULT_SPLIT_SEED
) -> dict[str, list[str]]:
    """``{"train": [...], "valid": [...]}``: disjoint lists covering ``names``, each in string-sorted order.

    ``int(valid_ratio * n)`` validation demos (at least one when n >= 2 and the ratio is above 0), chosen by
    shuffling a 0/1 vector with ``np.random.RandomState(seed)`` as robomimic's script does with the global RNG.
    """
    ratio = check_valid_ratio(valid_ratio)
    demos = sorted(names)  # robomimic sorts f["data"].keys() as strings; the shuffle is over that order
    n = len(demos)
    num_valid = int(ratio * n)
    if num_valid == 0 and ratio > 0 and n >= 2:
        num_valid = 1
    is_valid = np.zeros(n)
    is_valid[:num_valid] = 1.0
    np.random.RandomState(seed).shuffle(is_valid)
    return {"train": [d for d, v in zip(demos, is_valid, strict=True) if not v],
            "valid": [d for d, v in zip(demos, is_valid, strict=True) if v]}


def write_split(
    path: PathLike, valid_ratio: float = DEFAULT_VALID_RATIO, seed: int = DEFAULT_SPLIT_SEED
) -> dict[str, list[str]]:
    """Replace ``mask/train`` and ``mask/valid`` of the dataset at ``path``; returns the split.

    The file is rewritten atomically (a copy beside it, edited, then renamed over it), so a crash leaves the
    old file; other masks are kept.
    """
    path = Path(path)
    check_valid_ratio(valid_ratio)
    with _open(path) as f:  # a missing or non-HDF5 file fails here, before anything is copied
        names = _sorted_demos(_data_group(f, path))
    split = split_train_valid(names, valid_ratio, seed)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        shutil.copyfile(path, tmp)
        with _open(tmp, "a") as f:
            _write_masks(f, split, names)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return split


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mgtorch.data.split",
        description="Write mask/train and mask/valid into a robomimic HDF5 file, as robomimic's split_train_val.py.")
    parser.add_argument("file", type=Path)
    parser.add_argument("--ratio", type=float, default=DEFAULT_VALID_RATIO,
                        help="validation ratio in [0, 1) (default 0.1)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SPLIT_SEED,
                        help="seed of the shuffle (default 0, robomimic's)")
    args = parser.parse_args(argv)
    try:
        split = write_split(args.file, args.ratio, args.seed)
    except MGTorchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    total = len(split["train"]) + len(split["valid"])
    print(f"{len(split['valid'])} validation demonstrations out of {total} total demonstrations in {args.file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
