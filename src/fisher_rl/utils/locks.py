"""An inter-process file lock, so parallel sweep jobs never build the same file twice."""

from __future__ import annotations

import contextlib
from pathlib import Path

from filelock import FileLock

__all__ = ["file_lock"]


@contextlib.contextmanager
def file_lock(path):
    """Hold an exclusive lock on ``<path>.lock`` (``filelock``: ``flock`` where the filesystem has
    it), blocking until it is free, with no timeout: the holder is building the file, which takes
    as long as it takes. The lock's folder is made if missing.

    The holder removes ``<path>.lock`` before it lets go, so no empty lock file stays beside the
    data. That is safe with ``flock``: a waiter that then gets the lock of the removed file sees
    that it has no name left (``filelock`` checks the link count) and locks a new one, where the
    next waiter queues."""
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(lock):
        try:
            yield
        finally:
            lock.unlink(missing_ok=True)
