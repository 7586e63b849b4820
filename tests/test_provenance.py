"""The git commit that dataset files record as their provenance."""

from fisher_rl.data.mcap_write import git_commit


def test_provenance_reads_the_commit_of_a_repository_a_worktree_and_a_detached_head(tmp_path):
    main, sha, other = tmp_path / "main", "a" * 40, "b" * 40
    (main / ".git" / "refs" / "heads").mkdir(parents=True)
    (main / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (main / ".git" / "refs" / "heads" / "main").write_text(sha + "\n")
    (main / "src" / "pkg").mkdir(parents=True)
    assert git_commit(main / "src" / "pkg") == sha
    # `git worktree add ../wt`: a .git file pointing at <main>/.git/worktrees/wt, refs shared
    wt, meta = tmp_path / "wt", main / ".git" / "worktrees" / "wt"
    meta.mkdir(parents=True)
    (wt / "src").mkdir(parents=True)
    (wt / ".git").write_text(f"gitdir: {meta}\n")
    (meta / "commondir").write_text("../..\n")
    (meta / "HEAD").write_text("ref: refs/heads/main\n")
    assert git_commit(wt / "src") == sha
    (meta / "HEAD").write_text(other + "\n")  # detached
    assert git_commit(wt / "src") == other
    (main / ".git" / "refs" / "heads" / "main").unlink()  # after `git gc`: packed refs only
    (main / ".git" / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha} refs/heads/main\n")
    assert git_commit(main / "src") == sha
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / ".git").write_text("not a gitdir line\n")
    assert git_commit(broken) == "unknown"
