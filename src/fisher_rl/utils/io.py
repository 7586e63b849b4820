"""Atomic file writes: write to a temporary name beside the target, rename when complete."""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from pathlib import Path

__all__ = ["atomic_copy", "atomic_path", "atomic_write_text"]


@contextlib.contextmanager
def atomic_path(path, overwrite: bool = True):
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise FileExistsError(f"{path} already exists")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def atomic_copy(src, dst) -> Path:
    """Copy the file ``src`` onto ``dst`` (its bytes and modification time)
    through a temporary name."""
    with atomic_path(dst) as tmp:
        shutil.copy2(src, tmp)
    return Path(dst)


def json_safe(obj):
    """``obj`` with non-finite floats replaced by ``None`` (strict JSON has no inf/NaN;
    e.g. the minimum obstacle distance of an obstacle-free scenario is +inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
