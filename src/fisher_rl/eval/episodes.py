"""Indicators of recorded datasets: TED transitions regrouped into padded episodes."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch.nn.utils.rnn import pad_sequence

from ..envs.metrics import tracking_indicators

__all__ = ["split_episodes", "dataset_indicators"]


def split_episodes(td: TensorDictBase, key) -> tuple[torch.Tensor, torch.Tensor]:
    """``td[key]`` regrouped as ``[E, T_max, ...]`` (zero-padded) and the ``[E, T_max]`` valid mask.

    Episodes are the contiguous runs of equal ``"episode"`` ids."""
    ep = td.get("episode")
    _, counts = torch.unique_consecutive(ep, return_counts=True)
    parts = torch.split(td.get(key), counts.tolist())
    padded = pad_sequence(parts, batch_first=True)
    valid = pad_sequence([torch.ones(int(c), dtype=torch.bool) for c in counts], batch_first=True)
    return padded, valid


def dataset_indicators(td: TensorDictBase, obstacles: torch.Tensor, dt: float, d_safe: float = 8.0):
    """Six indicators (+ lambda) per recorded episode of a TED dataset."""
    pos, valid = split_episodes(td, ("next", "agents", "position"))
    tgt, _ = split_episodes(td, ("next", "target", "position"))
    return tracking_indicators(pos, tgt, obstacles, dt, valid=valid, d_safe=d_safe)
