"""The replay buffer an off-policy run fills, and its state in a checkpoint."""

from __future__ import annotations

import torch
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

__all__ = ["make_replay_buffer", "buffer_state", "load_buffer_state"]


def make_replay_buffer(size: int, batch_size: int, device="cpu") -> TensorDictReplayBuffer:
    """Uniform replay over a ``LazyTensorStorage`` of ``size`` transitions."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(size), device=torch.device(device)),
        sampler=RandomSampler(),
        batch_size=int(batch_size),
    )


def buffer_state(buffer: TensorDictReplayBuffer) -> dict:
    """The buffer's state with only its filled rows (a ``LazyTensorStorage`` state_dict would
    hold the whole preallocated capacity)."""
    sd = buffer.state_dict()
    n = len(buffer)
    data = buffer.storage[:n].clone() if n else None
    sd["_storage"] = {"_storage": {}, "initialized": False, "_len": 0}
    return {"state": sd, "data": data}


def load_buffer_state(buffer: TensorDictReplayBuffer, state: dict) -> None:
    """Refill an empty ``buffer`` with what :func:`buffer_state` saved, rows
    in their storage order."""
    if len(buffer):
        raise ValueError("a replay buffer is restored into an empty one only")
    sd = dict(state["state"])
    if state["data"] is not None:
        buffer.extend(state["data"])  # into rows 0..n-1, in storage order, as they were
    sd["_storage"] = buffer.storage.state_dict()  # what is now there (no copy: same tensors)
    buffer.load_state_dict(sd)  # writer cursor, sampler, batch size as they were
