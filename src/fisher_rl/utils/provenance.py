"""Where a file came from: the code's version and git commit, and the time, for every artefact."""

from __future__ import annotations

import datetime as _dt
import functools
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["git_commit", "code_commit", "code_version", "utc_now", "PACKAGE_DIR"]

#: the fisher_rl package's directory (its checkout's commit is the code's)
PACKAGE_DIR = Path(__file__).resolve().parents[1]


def git_commit(start: Path) -> str:
    """The commit checked out in the repository holding ``start`` (``git rev-parse HEAD``, so a
    worktree, a submodule, a detached head and packed refs all work), or ``'unknown'`` when
    ``start`` is in no repository or git is not installed."""
    start = Path(start)
    where = start if start.is_dir() else start.parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):  # no git, or no such directory
        return "unknown"
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and len(sha) == 40 else "unknown"


@functools.lru_cache(maxsize=1)
def code_commit() -> str:
    """The git commit of the installed fisher_rl package ('unknown' for an install outside git)."""
    return git_commit(PACKAGE_DIR)


def code_version() -> str:
    """The installed fisher_rl distribution's version ('unknown' when it is not installed)."""
    try:
        return metadata.version("fisher_rl")
    except metadata.PackageNotFoundError:
        return "unknown"


def utc_now() -> str:
    return (
        _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    )
