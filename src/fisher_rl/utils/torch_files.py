"""Checkpoints and policy files as tensors and plain data only, read with ``weights_only=True``.

``torch.load(weights_only=False)`` runs whatever pickled code a file carries, and a results
registry invites people to load files they did not make. So every file the project writes with
:func:`save_state` holds only tensors, numbers, strings, ``None`` and dicts / lists / tuples of
them: a ``TensorDict`` is stored as its nested dict of tensors and batch size, a numpy array as a
tensor, each under a small marker, and :func:`load_state` turns them back. :func:`load_state`
reads with ``weights_only=True`` and no extra allowed globals, so a file with any other object in
it (a pickled payload included) is refused with one line, before anything in it runs.
"""

from __future__ import annotations

import pickle
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from .io import atomic_path

__all__ = ["to_plain", "from_plain", "save_state", "load_state", "UnsafeFileError"]

_TD, _ND = "__tensordict__", "__ndarray__"


class UnsafeFileError(ValueError):
    """A torch file holds objects other than tensors and plain data."""


def to_plain(obj: Any) -> Any:
    """``obj`` with every TensorDict, numpy array, numpy scalar and Enum member (a config's choice,
    :mod:`fisher_rl.choices`) turned into plain data."""
    if isinstance(obj, TensorDictBase):  # nested tensordicts keep their own batch sizes
        return {
            _TD: True,
            "data": {k: to_plain(v) for k, v in obj.items()},
            "batch_size": list(obj.batch_size),
        }
    if isinstance(obj, np.ndarray):
        return {_ND: torch.from_numpy(np.ascontiguousarray(obj)).clone(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(to_plain(v) for v in obj)
    if isinstance(obj, list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Enum):  # a str Enum would pickle as its class, which weights_only refuses
        return obj.value
    return obj


def from_plain(obj: Any) -> Any:
    """The inverse of :func:`to_plain`."""
    if isinstance(obj, dict):
        if obj.get(_TD) is True:
            return TensorDict(from_plain(obj["data"]), batch_size=obj["batch_size"])
        if _ND in obj:
            return obj[_ND].numpy().astype(obj["dtype"], copy=True)
        return {k: from_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(from_plain(v) for v in obj)
    if isinstance(obj, list):
        return [from_plain(v) for v in obj]
    return obj


def save_state(path, obj: Any) -> Path:
    """Write ``obj`` (see :func:`to_plain`) to ``path`` atomically (temp file + rename)."""
    with atomic_path(path) as tmp:
        torch.save(to_plain(obj), tmp)
    return Path(path)


def load_state(path, *, what: str = "file", mmap: bool = False) -> Any:
    """Read a file written by :func:`save_state` with ``weights_only=True``.

    Raises ``FileNotFoundError`` for a missing file, :class:`UnsafeFileError` for a file holding
    other objects (nothing in it runs) and ``ValueError`` for one that is not a torch file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        lines = [
            ln.strip()
            for ln in text.split("WeightsUnpickler error:")[-1].splitlines()[1:]
            if ln.strip()
        ]
        reason = next(
            (ln for ln in lines if "GLOBAL" in ln), lines[0] if lines else type(exc).__name__
        )
        if "GLOBAL" not in text:  # not a torch file at all
            raise ValueError(f"{path}: not a readable {what} ({reason[:200]})") from None
        raise UnsafeFileError(
            f"{path}: refused: this {what} holds Python objects other than tensors and plain "
            f"data, which could run code when loaded ({reason[:160]})"
        ) from None
    except RuntimeError as exc:
        if mmap and "mmap" in str(exc):
            return load_state(path, what=what, mmap=False)
        raise ValueError(
            f"{path}: not a readable {what} ({str(exc).splitlines()[0][:200]})"
        ) from None
    except Exception as exc:  # truncated, not a torch file, ...
        raise ValueError(
            f"{path}: not a readable {what} ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:200] if str(exc) else ''})"
        ) from None
    return from_plain(state)
