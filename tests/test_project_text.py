"""The project's text speaks of the project: no narration of the work periods that made it, and
no pointers to a fact sheet outside the repository (docs/references.md holds those facts).

Every text file that git knows of (tracked, or new and not ignored) is read, except the committed
results registry (``results/``) and binary files; each forbidden phrase is reported as
``file:line: text``. The patterns are assembled from pieces so that this file does not match them.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: folders whose files are data, not project text
SKIP_DIRS = ("results/",)
#: suffixes of binary files (anything else is read, and skipped if it is not UTF-8 text)
BINARY_SUFFIXES = {
    ".png",
    ".gif",
    ".jpg",
    ".jpeg",
    ".svg",
    ".pdf",
    ".pt",
    ".pth",
    ".mcap",
    ".npz",
    ".npy",
    ".pkl",
    ".gz",
    ".zip",
    ".whl",
    ".tar",
    ".so",
    ".ico",
}

_WORD = "sess" + "ion"
_FACT_SHEET = "REFER" + "ENCE"
#: (name, pattern): the word for a work period (whole word, any case), and the outside fact sheet
FORBIDDEN = (
    (f"the word '{_WORD}'", re.compile(rf"\b{_WORD}s?\b", re.IGNORECASE)),
    (f"'{_FACT_SHEET} §'", re.compile(re.escape(_FACT_SHEET + " §"))),
    (f"'{_FACT_SHEET}.md'", re.compile(re.escape(_FACT_SHEET + ".md"))),
)


def _project_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout
    names = sorted({n for n in out.decode("utf-8").split("\0") if n})
    return [
        ROOT / n
        for n in names
        if not n.startswith(SKIP_DIRS) and Path(n).suffix.lower() not in BINARY_SUFFIXES
    ]


def _text(path: Path) -> str | None:
    """The file's text, or None for a missing, binary or non-UTF-8 file."""
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        return None  # deleted in the work tree, or a submodule
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def forbidden_lines(paths) -> list[str]:
    """``file:line: [what] text`` for every line of ``paths`` that holds a forbidden phrase."""
    hits = []
    for path in paths:
        text = _text(path)
        if text is None:
            continue
        rel = path.relative_to(ROOT).as_posix()
        for no, line in enumerate(text.splitlines(), 1):
            for name, pattern in FORBIDDEN:
                if pattern.search(line):
                    hits.append(f"{rel}:{no}: [{name}] {line.strip()[:160]}")
    return hits


def test_the_patterns_match_what_they_should_and_not_more():
    word, sheet = "sess" + "ion", "REFER" + "ENCE"
    assert FORBIDDEN[0][1].search(f"found in {word} 13") and FORBIDDEN[0][1].search(
        f"{word.title()}s 2-6"
    )
    assert not FORBIDDEN[0][1].search(f"ob{word}, {word}al, multi{word}")  # whole words only
    assert FORBIDDEN[1][1].search(f"({sheet} §4)") and FORBIDDEN[2][1].search(f"see {sheet}.md")
    assert not any(
        p.search("docs/references.md §6, REFERENCES = (EXPERTS, PURSUIT)") for _, p in FORBIDDEN
    )


def test_project_text_names_no_work_periods_and_no_outside_fact_sheet():
    files = _project_files()
    assert any(p.name == "test_project_text.py" for p in files)  # the walk sees this very file
    hits = forbidden_lines(files)
    assert not hits, "project text must speak of the project only:\n" + "\n".join(hits)
