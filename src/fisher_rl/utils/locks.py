"""An inter-process file lock, so parallel sweep jobs never build the same file twice."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

__all__ = ["file_lock"]


@contextlib.contextmanager
def file_lock(path):
    """Hold an exclusive ``flock`` on ``<path>.lock`` (blocks until it is free)."""
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
