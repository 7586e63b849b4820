"""The git commit that every artefact records as its provenance (``git rev-parse``)."""

import shutil
import subprocess

import pytest

from fisher_rl.utils.provenance import code_commit, git_commit

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(cwd, *args):
    env = {
        "GIT_AUTHOR_NAME": "t",
        "GIT_AUTHOR_EMAIL": "t@t",
        "GIT_COMMITTER_NAME": "t",
        "GIT_COMMITTER_EMAIL": "t@t",
        "HOME": str(cwd),
        "PATH": "/usr/bin:/bin:/usr/local/bin",
    }
    return subprocess.run(
        ["git", *args], cwd=cwd, env=env, check=True, capture_output=True, text=True
    ).stdout.strip()


@needs_git
def test_provenance_reads_the_commit_of_a_repository_a_worktree_and_a_detached_head(tmp_path):
    main = tmp_path / "main"
    (main / "src" / "pkg").mkdir(parents=True)
    _git(main, "init", "-q", "-b", "main")
    (main / "a.txt").write_text("a")
    _git(main, "add", "a.txt")
    _git(main, "commit", "-q", "-m", "one")
    first = _git(main, "rev-parse", "HEAD")
    assert len(first) == 40 and git_commit(main / "src" / "pkg") == first
    (main / "a.txt").write_text("b")
    _git(main, "commit", "-q", "-am", "two")
    second = _git(main, "rev-parse", "HEAD")
    # a worktree at the first commit, detached
    _git(main, "worktree", "add", "-q", str(tmp_path / "wt"), first)
    assert git_commit(tmp_path / "wt") == first
    assert git_commit(main) == second
    _git(main, "gc", "-q")  # packed refs
    assert git_commit(main) == second


def test_provenance_outside_a_repository_or_without_git_is_unknown(tmp_path, monkeypatch):
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / ".git").write_text("not a gitdir line\n")
    assert git_commit(broken) == "unknown"
    assert git_commit(tmp_path / "no such dir") == "unknown"
    monkeypatch.setenv("PATH", str(tmp_path))  # no git on the PATH
    assert git_commit(tmp_path) == "unknown"


def test_a_package_outside_any_checkout_records_unknown(tmp_path, monkeypatch):
    """As when installed from a wheel into site-packages: no repository holds the package."""
    from fisher_rl.utils import provenance

    site = tmp_path / "site-packages" / "fisher_rl"
    site.mkdir(parents=True)
    monkeypatch.delenv("GIT_DIR", raising=False)
    # git looks no higher than tmp_path
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    monkeypatch.setattr(provenance, "PACKAGE_DIR", site)
    code_commit.cache_clear()
    try:
        assert code_commit() == "unknown"
    finally:
        code_commit.cache_clear()


@needs_git
def test_the_package_knows_its_own_commit():
    sha = code_commit()
    assert sha == "unknown" or len(sha) == 40
