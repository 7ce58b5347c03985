"""robomimic-layout HDF5 datasets: the Episode record, atomic and resumable writers, validating readers.

The code lives in three modules: ``robomimic_format`` (the layout, documented there, :class:`Episode` and the
shared helpers), ``robomimic_writer`` (:func:`write_dataset`, :class:`DatasetWriter`) and ``robomimic_reader``
(reading and validation); this module is their public face.
"""

from mgtorch.data.robomimic_format import Episode, PathLike
from mgtorch.data.robomimic_reader import (
    check_finite,
    first_nonfinite_step,
    list_demos,
    open_for_reading,
    read_dataset,
    read_env_args,
    read_episode,
    read_masks,
    validate_dataset,
)
from mgtorch.data.robomimic_writer import DatasetWriter, write_dataset

__all__ = ["DatasetWriter", "Episode", "PathLike", "check_finite", "first_nonfinite_step", "list_demos",
           "open_for_reading", "read_dataset", "read_env_args", "read_episode", "read_masks", "validate_dataset",
           "write_dataset"]
