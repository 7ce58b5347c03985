"""robomimic-layout HDF5 datasets: the Episode record, atomic and resumable writers, validating readers.

Layout (what robomimic's ``SequenceDataset`` reads, plus MimicGen's ``datagen_info``)::

    data                        attrs: total (sum of num_samples), env_args (JSON string), extra attrs
    data/demo_<i>               attrs: num_samples = T, the episode's attrs
        actions     [T, A]      states  [T, S] float64, flat MuJoCo state at the start of each step
        rewards     [T]         dones   [T] int64
        obs/<key>   [T, ...]    next_obs/<key> [T, ...]
        datagen_info/<key>      [T, ...]; a "/" in a key nests groups ("object_poses/cubeA" [T, 4, 4])
        initial_state [S]       only when the episode carries one (else states[0] is the initial state)
    mask/<name>                 demo names as fixed-length bytes, e.g. mask/train, mask/valid

``num_samples`` is the last thing written into a demo group: it marks the demo as complete, which is how
a resumed :class:`DatasetWriter` tells a finished demo from one that a crash cut short.

The code lives in three modules: ``robomimic_format`` (this layout, :class:`Episode`, shared helpers),
``robomimic_writer`` (:func:`write_dataset`, :class:`DatasetWriter`) and ``robomimic_reader`` (reading and
validation); this module is their public face.
"""

from mgtorch.data.robomimic_format import Episode, PathLike
from mgtorch.data.robomimic_reader import list_demos, read_dataset, read_episode, read_masks, validate_dataset
from mgtorch.data.robomimic_writer import DatasetWriter, write_dataset

__all__ = ["DatasetWriter", "Episode", "PathLike", "list_demos", "read_dataset", "read_episode", "read_masks",
           "validate_dataset", "write_dataset"]
