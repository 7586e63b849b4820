"""Datasets: TED TensorDicts on disk as MCAP files, and loading them into replay buffers.

See ``docs/dataset.md`` for the on-disk format.
"""

from .buffers import WeightedSliceSampler, load_sequences, load_transitions, slice_starts
from .mcap_layout import SCHEMA_VERSION, DatasetError, DatasetExistsError, DatasetNotFoundError
from .mcap_read import DatasetInfo, dataset_info, iter_episodes, read_dataset
from .mcap_write import write_dataset

__all__ = [
    "SCHEMA_VERSION",
    "DatasetError",
    "DatasetExistsError",
    "DatasetInfo",
    "DatasetNotFoundError",
    "dataset_info",
    "iter_episodes",
    "load_sequences",
    "slice_starts",
    "WeightedSliceSampler",
    "load_transitions",
    "read_dataset",
    "write_dataset",
]
