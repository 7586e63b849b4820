"""Evaluations as the report reads them: found under paths, loaded and checked, grouped.

An evaluation is a run directory's ``evaluation.json`` (``stage=evaluate``) or a results registry's
``evaluation_<suite>.json`` entry (:mod:`fisher_rl.eval.results`). A report groups them by
(scenario, N, suite); walking a pipeline's work dir skips the evaluations of its earlier configs.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

from .results import ENTRY_PREFIX, check_entry

__all__ = ["EVALUATION_KIND", "find_evaluations", "load_evaluation", "group_evaluations"]

#: ``evaluation.json``'s ``kind`` (and a registry entry's): what ``stage=report`` looks for
EVALUATION_KIND = "fisher_rl.evaluation"


def _latest_pipeline_evaluations(work: Path) -> set[Path] | None:
    """The evaluation dirs of the latest ``stage=pipeline`` run over the work dir ``work``, from
    its ``pipeline.json`` (in ``work`` or in the run dir above it); None if there is none."""
    for f in (work / "pipeline.json", work.parent / "pipeline.json"):
        if f.is_file():
            try:
                dirs = json.loads(f.read_text()).get("steps", {}).get("evaluate", [])
            except (OSError, ValueError, AttributeError):
                continue
            listed = {Path(d).resolve() for d in dirs}
            if any(d.parent == work.resolve() for d in listed):
                return listed
    return None


def _superseded(hit: Path, latest_of: dict) -> bool:
    """A pipeline evaluation that the latest pipeline run in its work dir no longer lists (a step
    of an earlier config): walking a sweep directory skips it, so that two recipes never mix.
    ``latest_of`` caches each work dir's listing over one walk."""
    d = hit.parent
    if not d.name.startswith("evaluate-"):
        return False
    if d.parent not in latest_of:
        latest_of[d.parent] = _latest_pipeline_evaluations(d.parent)
    latest = latest_of[d.parent]
    return latest is not None and d.resolve() not in latest


def find_evaluations(paths: Iterable) -> list[Path]:
    """Every ``evaluation.json`` named by ``paths`` (files, or directories walked recursively).

    Walking a directory skips the evaluations of earlier configs in a pipeline work dir (those
    that the latest ``pipeline.json`` there does not list); files named directly are kept."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            found.append(p)
        elif p.is_dir():
            hits = sorted({*p.rglob("evaluation.json"), *p.rglob(f"{ENTRY_PREFIX}_*.json")})
            if not hits:
                raise ValueError(
                    f"{p}: no evaluation.json or registry entry under this directory "
                    "(run stage=evaluate first)"
                )
            latest_of: dict = {}
            kept = [h for h in hits if not _superseded(h, latest_of)]
            if len(kept) < len(hits):
                print(
                    f"{p}: skipped {len(hits) - len(kept)} evaluation(s) of earlier pipeline "
                    "configs (not in the latest pipeline.json of their work dir)"
                )
            found.extend(kept)
        else:
            raise FileNotFoundError(f"{p}: no such file or directory")
    return list(dict.fromkeys(found))


def load_evaluation(path) -> dict:
    """An ``evaluation.json`` as a dict (with ``_path``), checked for the keys the report uses."""
    path = Path(path)
    try:
        ev = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(
            f"{path}: not a readable evaluation.json ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(ev, dict) or ev.get("kind") != EVALUATION_KIND:
        raise ValueError(
            f"{path}: not a fisher_rl evaluation "
            f"(kind={ev.get('kind') if isinstance(ev, dict) else None!r})"
        )
    missing = [k for k in ("method", "scenario", "n_agents", "summary") if k not in ev]
    if missing:
        raise ValueError(f"{path}: evaluation.json lacks {', '.join(missing)}")
    if not isinstance(ev.get("suite"), dict):
        raise ValueError(
            f"{path}: an evaluation made before evaluation suites (on the unperturbed env, every "
            "episode the same); re-evaluate its policy with stage=evaluate evaluate.suite=test"
        )
    check_entry(path, ev)
    ev["_path"] = path
    return ev


def group_evaluations(
    evals: list[dict], group: bool = False
) -> dict[tuple[str, int, str], list[dict]]:
    """``{(scenario, n_agents, suite): [evaluations]}``; refuses several groups unless ``group``."""
    groups: dict[tuple[str, int, str], list[dict]] = defaultdict(list)
    for ev in evals:
        groups[(str(ev["scenario"]), int(ev["n_agents"]), str(ev["suite"].get("name")))].append(ev)
    if len(groups) > 1 and not group:
        what = ", ".join(
            f"scenario {s} N={n} suite {u} ({len(v)} file(s), e.g. {v[0]['_path']})"
            for (s, n, u), v in sorted(groups.items())
        )
        raise ValueError(
            f"evaluations of different scenarios, agent counts or suites: {what}; "
            f"pass report.group=true for one table per (scenario, N, suite)"
        )
    return dict(sorted(groups.items()))
