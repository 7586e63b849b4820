"""One-line argument checks shared by the environments."""

from __future__ import annotations

import torch

__all__ = ["check_int", "check_device"]


def check_int(name: str, value, minimum: int) -> int:
    """``value`` if it is an integer (not a bool) ``>= minimum``; else a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def check_device(device) -> torch.device:
    """``device`` as a :class:`torch.device` if tensors can be made there; else a one-line
    ValueError naming it. Without this check a device this torch build or machine lacks fails
    only at the first tensor, with an AssertionError from deep inside torch."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device {device!r} is not a torch device: {err}") from None
    name = device if isinstance(device, str) else str(dev)
    if dev.type == "cuda":
        if not torch.backends.cuda.is_built():
            raise ValueError(f"device {name!r} is not available: this torch build has no CUDA")
        count = torch.cuda.device_count()
        if count == 0:
            raise ValueError(f"device {name!r} is not available: no CUDA device is visible")
        if dev.index is not None and dev.index >= count:
            raise ValueError(
                f"device {name!r} is not available: CUDA device index {dev.index} is out of range "
                f"({count} device(s) visible)"
            )
    elif dev.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device {name!r} is not available: no MPS device on this machine")
    elif dev.type not in ("cpu", "meta"):
        backend = getattr(torch, dev.type, None)
        if not callable(getattr(backend, "is_available", None)) or not backend.is_available():
            raise ValueError(f"device {name!r} is not available on this machine")
    return dev
