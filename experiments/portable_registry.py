"""Rewrite a results registry's entries so that they name no machine's folders.

    python experiments/portable_registry.py results/<experiment> [results/<other> ...]

Each ``<registry>/<run>/evaluation_<suite>.json`` whose ``policy`` or ``checkpoint`` names the file
a run wrote on the machine that trained it gets ``<run>/policy.pt`` instead: the copy beside it that
it measured, relative to the registry (``fisher_rl.eval.results.make_portable``). Every other field
stays as it is. ``stage=evaluate evaluate.registry=...`` writes new entries that way already; a
report built from the registry (``python -m fisher_rl stage=report path=<registry>``) then holds no
absolute path.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fisher_rl.eval.results import make_portable


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("registries", nargs="+", type=Path, help="results/<experiment> directories")
    args = ap.parse_args(argv)
    for registry in args.registries:
        if not registry.is_dir():
            print(f"error: {registry} is not a directory", file=sys.stderr)
            return 2
        changed = make_portable(registry)
        print(f"{registry}: {len(changed)} entr{'y' if len(changed) == 1 else 'ies'} rewritten")
        for path in changed:
            print(f"  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
