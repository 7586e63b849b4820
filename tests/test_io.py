"""Atomic writes: a target is either its old content or the complete new one, never a part."""

from __future__ import annotations

import os

import pytest

from fisher_rl.utils.io import atomic_copy, atomic_path, atomic_write_text


def test_atomic_copy_copies_bytes_and_time_and_leaves_no_temporary(tmp_path):
    src = tmp_path / "a.png"
    src.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    os.utime(src, (1_000_000, 1_000_000))
    dst = atomic_copy(src, tmp_path / "out" / "a.png")  # the folder is made
    assert dst.read_bytes() == src.read_bytes() and dst.stat().st_mtime == 1_000_000
    assert sorted(p.name for p in dst.parent.iterdir()) == ["a.png"]


def test_a_failed_copy_leaves_the_target_as_it_was(tmp_path):
    dst = tmp_path / "report.md"
    dst.write_text("old\n")
    with pytest.raises(FileNotFoundError):
        atomic_copy(tmp_path / "missing.md", dst)
    assert dst.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == [
        "report.md"
    ]


def test_atomic_path_keeps_the_old_file_on_an_error_and_refuses_overwrite_when_asked(tmp_path):
    dst = atomic_write_text(tmp_path / "x.txt", "one\n")
    with pytest.raises(RuntimeError), atomic_path(dst) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert dst.read_text() == "one\n" and sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]
    with (
        pytest.raises(FileExistsError, match="x.txt already exists"),
        atomic_path(dst, overwrite=False),
    ):
        pass
