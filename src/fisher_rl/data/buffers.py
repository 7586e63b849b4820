"""Datasets into TorchRL replay buffers, for offline training.

Why a helper: the whole dataset goes into a ``LazyTensorStorage`` with one
``extend`` call (one allocation, one copy), and sequence sampling is set up so
that slices never cross an episode boundary.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, SliceSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler

from .mcap_layout import DatasetError
from .mcap_read import read_dataset


class WeightedSliceSampler(Sampler):
    """Slices of ``slice_len`` consecutive storage steps whose start is drawn with fixed
    probabilities ``start_weights`` (``[T]``, zero where no slice may start).

    TorchRL's ``PrioritizedSliceSampler`` does this with sum trees from its C++ extension, which
    this torchrl build cannot load against torch 2.13; the weights here never change, so an
    inverse-CDF draw (``searchsorted`` on their cumulative sum) is all it takes."""

    def __init__(
        self, start_weights: torch.Tensor, slice_len: int, generator: torch.Generator | None = None
    ):
        super().__init__()
        w = torch.as_tensor(start_weights, dtype=torch.float64).reshape(-1)
        self.slice_len = int(slice_len)
        self._cdf = torch.cumsum(w / w.sum(), 0)
        self._rng = generator

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if batch_size % self.slice_len:
            raise ValueError(
                f"batch_size ({batch_size}) must be a multiple of slice_len ({self.slice_len})"
            )
        u = (
            torch.rand(batch_size // self.slice_len, dtype=torch.float64, generator=self._rng)
            * self._cdf[-1]
        )
        starts = torch.searchsorted(self._cdf, u, right=True).clamp_max(len(self._cdf) - 1)
        return (starts.unsqueeze(1) + torch.arange(self.slice_len)).reshape(-1), {}

    def _empty(self):
        pass

    #: the file in the sampler's folder of a dumped buffer (``<dir>/sampler``) that holds its state
    STATE_FILE = "weighted_slice_sampler.pt"

    def dumps(self, path):
        """Write :meth:`state_dict` into the folder ``path``, as TorchRL's samplers do when their
        buffer is dumped. The start weights come from the caller, not from the storage, so a
        loaded buffer samples from the dumped distribution only if they are saved with it."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / self.STATE_FILE)

    def loads(self, path):
        """Read back what :meth:`dumps` wrote into the folder ``path``."""
        self.load_state_dict(torch.load(Path(path) / self.STATE_FILE, weights_only=True))

    def state_dict(self) -> dict:
        return {"cdf": self._cdf, "slice_len": self.slice_len}

    def load_state_dict(self, state_dict: dict) -> None:
        self._cdf, self.slice_len = state_dict["cdf"], int(state_dict["slice_len"])


def _episode_bounds(ep: torch.Tensor) -> torch.Tensor:
    """``[n_episodes + 1]`` start indices of the runs of equal ids in ``ep``, then ``len(ep)``."""
    change = torch.nonzero(ep[1:] != ep[:-1]).flatten() + 1
    return torch.cat([torch.zeros(1, dtype=torch.long), change, torch.tensor([len(ep)])])


def slice_starts(episode: torch.Tensor, slice_len: int) -> torch.Tensor:
    """``[T]`` bool: the steps where a slice of ``slice_len`` steps fits before the end of its
    episode (consecutive equal ``episode`` ids)."""
    ep = episode.reshape(-1)
    bounds = _episode_bounds(ep)
    lengths = torch.diff(bounds)
    pos = torch.arange(len(ep)) - torch.repeat_interleave(bounds[:-1], lengths)
    return pos <= torch.repeat_interleave(lengths, lengths) - slice_len


def _load(source: str | os.PathLike | TensorDictBase) -> TensorDictBase:
    td = source if isinstance(source, TensorDictBase) else read_dataset(source)
    if td.batch_dims != 1 or td.batch_size[0] == 0:
        raise DatasetError(
            f"{_name(source)}: expected a non-empty dataset of batch_size [T], got "
            f"{list(td.batch_size)}"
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
    *,
    start_weights: torch.Tensor | None = None,
    **rb_kwargs,
) -> TensorDictReplayBuffer:
    """A buffer that samples ``batch_size // slice_len`` slices of ``slice_len`` consecutive steps.

    Slices stay inside one episode (``SliceSampler(traj_key="episode",
    strict_length=True)``); episodes shorter than ``slice_len`` are never
    sampled. A batch is flat, ``[batch_size]``: ``batch.reshape(-1, slice_len)``
    gives ``[n_slices, slice_len]``. As usual for TorchRL, the sampler marks the
    last step of each slice in ``("next", "truncated")`` and the first in
    ``"is_init"``.

    ``SliceSampler`` draws an episode uniformly, then a start in it. With ``start_weights``
    (``[T]``, >= 0, one per step) a slice starts at step ``t`` with probability proportional to
    ``start_weights[t]`` instead (:class:`WeightedSliceSampler`); steps that cannot start a whole
    slice inside their episode get weight 0. Its slices carry no truncated / is_init marks.
    """
    name = _name(source)
    if slice_len < 1 or batch_size % slice_len:
        raise DatasetError(
            f"{name}: batch_size ({batch_size}) must be a positive multiple of "
            f"slice_len ({slice_len})"
        )
    td = _load(source)
    ep = td.get("episode").reshape(-1) if "episode" in td.keys() else None
    if ep is None:
        raise DatasetError(f"{name}: dataset has no 'episode' key, which slice sampling needs")
    longest = int(torch.diff(_episode_bounds(ep)).max())
    if longest < slice_len:
        raise DatasetError(
            f"{name}: every episode is shorter than slice_len={slice_len} (longest "
            f"has {longest} steps)"
        )
    if start_weights is None:
        sampler = SliceSampler(
            slice_len=slice_len, traj_key="episode", strict_length=True, cache_values=True
        )
        return _filled(td, sampler, batch_size, device, **rb_kwargs)
    w = torch.as_tensor(start_weights, dtype=torch.float64).reshape(-1)
    if w.shape[0] != len(ep) or not bool(torch.isfinite(w).all()) or bool((w < 0).any()):
        raise DatasetError(
            f"{name}: start_weights must be {len(ep)} finite values >= 0, one per step"
        )
    w = torch.where(slice_starts(ep, slice_len), w, torch.zeros_like(w))
    if not bool((w > 0).any()):
        raise DatasetError(
            f"{name}: no step with start_weights > 0 can start a slice of {slice_len} steps"
        )
    return _filled(td, WeightedSliceSampler(w, slice_len), batch_size, device, **rb_kwargs)
