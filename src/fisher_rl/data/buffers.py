"""Datasets into TorchRL replay buffers, for offline training.

Why a helper: the whole dataset goes into a ``LazyTensorStorage`` with one
``extend`` call (one allocation, one copy), and sequence sampling is set up so
that slices never cross an episode boundary.
"""

from __future__ import annotations

import os

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, SliceSampler, TensorDictReplayBuffer

from .mcap_layout import DatasetError
from .mcap_read import read_dataset


def _load(source: str | os.PathLike | TensorDictBase) -> TensorDictBase:
    td = source if isinstance(source, TensorDictBase) else read_dataset(source)
    if td.batch_dims != 1 or td.batch_size[0] == 0:
        raise DatasetError(
            f"{_name(source)}: expected a non-empty dataset of batch_size [T], got {list(td.batch_size)}"
        )
    return td


def _name(source) -> str:
    return "<TensorDict>" if isinstance(source, TensorDictBase) else str(source)


def _filled(
    td: TensorDictBase, sampler, batch_size: int, device, **rb_kwargs
) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(td.batch_size[0], device=torch.device(device)),
        sampler=sampler,
        batch_size=batch_size,
        **rb_kwargs,
    )
    rb.extend(td)
    return rb


def load_transitions(
    source: str | os.PathLike | TensorDictBase,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    **rb_kwargs,
) -> TensorDictReplayBuffer:
    """A buffer that samples ``batch_size`` independent transitions uniformly (with replacement).

    ``source`` is a dataset path or an already-read TensorDict; extra keyword
    arguments (``prefetch``, ``transform``, ...) go to ``TensorDictReplayBuffer``.
    """
    td = _load(source)
    return _filled(td, RandomSampler(), batch_size, device, **rb_kwargs)


def load_sequences(
    source: str | os.PathLike | TensorDictBase,
    slice_len: int,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    **rb_kwargs,
) -> TensorDictReplayBuffer:
    """A buffer that samples ``batch_size // slice_len`` slices of ``slice_len`` consecutive steps.

    Slices stay inside one episode (``SliceSampler(traj_key="episode",
    strict_length=True)``); episodes shorter than ``slice_len`` are never
    sampled. A batch is flat, ``[batch_size]``: ``batch.reshape(-1, slice_len)``
    gives ``[n_slices, slice_len]``. As usual for TorchRL, the sampler marks the
    last step of each slice in ``("next", "truncated")`` and the first in
    ``"is_init"``.
    """
    name = _name(source)
    if slice_len < 1 or batch_size % slice_len:
        raise DatasetError(
            f"{name}: batch_size ({batch_size}) must be a positive multiple of slice_len ({slice_len})"
        )
    td = _load(source)
    ep = td.get("episode").reshape(-1) if "episode" in td.keys() else None
    if ep is None:
        raise DatasetError(f"{name}: dataset has no 'episode' key, which slice sampling needs")
    change = torch.nonzero(ep[1:] != ep[:-1]).flatten() + 1
    bounds = torch.cat([torch.zeros(1, dtype=torch.long), change, torch.tensor([len(ep)])])
    longest = int(torch.diff(bounds).max())
    if longest < slice_len:
        raise DatasetError(
            f"{name}: every episode is shorter than slice_len={slice_len} (longest has {longest} steps)"
        )
    sampler = SliceSampler(
        slice_len=slice_len, traj_key="episode", strict_length=True, cache_values=True
    )
    return _filled(td, sampler, batch_size, device, **rb_kwargs)
