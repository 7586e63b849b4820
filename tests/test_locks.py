"""utils.locks.file_lock: one process at a time builds a shared file."""

from __future__ import annotations

import subprocess
import sys

import fisher_rl.utils.locks as locks_module
from fisher_rl.utils.locks import file_lock

HOLDER = """
import sys, time
from pathlib import Path
from fisher_rl.utils.locks import file_lock
with file_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(1.0)
    Path(sys.argv[2]).write_text("built by the holder")
"""


def test_a_second_process_waits_until_the_holder_releases(tmp_path):
    target = tmp_path / "new" / "shared.mcap"  # the lock's folder does not exist yet
    marker = tmp_path / "marker"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(target), str(marker)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with file_lock(target):  # blocks while the holder sleeps, so its write is done by now
            assert marker.read_text() == "built by the holder"
    finally:
        holder.wait(timeout=60)
    assert holder.returncode == 0 and (tmp_path / "new").is_dir()
    with file_lock(target):  # free again, and taken again at once
        pass


COUNTER = """
import importlib.util, sys
from pathlib import Path
# the module alone, without the package and its torch import
spec = importlib.util.spec_from_file_location("locks", sys.argv[4])
locks = importlib.util.module_from_spec(spec)
spec.loader.exec_module(locks)
file_lock = locks.file_lock
counter = Path(sys.argv[2])
for _ in range(int(sys.argv[3])):
    with file_lock(sys.argv[1]):
        n = int(counter.read_text()) if counter.exists() else 0
        counter.write_text(str(n + 1))  # a read-modify-write that loses counts unless exclusive
"""


def test_no_lock_file_is_left_and_holders_still_exclude_each_other(tmp_path):
    target, counter = tmp_path / "shared.mcap", tmp_path / "count"
    with file_lock(target):
        assert (tmp_path / "shared.mcap.lock").exists()
    assert not (tmp_path / "shared.mcap.lock").exists()
    module = locks_module.__file__
    args = [sys.executable, "-c", COUNTER, str(target), str(counter), "25", module]
    jobs = [subprocess.Popen(args) for _ in range(3)]
    assert [job.wait(timeout=120) for job in jobs] == [0, 0, 0]
    assert counter.read_text() == "75"  # no two holders at once, though each removed the lock file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["count"]
