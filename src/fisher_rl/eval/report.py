"""The evaluation report: the paper's Table 2 over a sweep, Fig. 7 trajectories, training curves.

:func:`build_report` reads ``evaluation.json`` files (written by ``stage=evaluate``), groups them
by (scenario, N), and writes ``report.md``, ``report.json`` and PNG figures into ``out_dir``:

* a table per group: rows are the six indicators and lambda, columns the methods; a cell is the
  mean ± std **across training seeds** of each seed's mean over its evaluation episodes
  (population std, so one seed shows ± 0.00; several evaluations of one seed are averaged first);
* ``trajectories_<group>.png``: one panel per method, the first episode of its first seed, read
  from the evaluation's MCAP file (obstacles, d_safe circles, target path, AUV paths);
* ``curves_<group>_<x>.png``: ``normalised_return`` of the training runs (the checkpoint's
  directory's ``metrics.json``) against episodes (stage 1) or updates (stage 2), mean ± std
  bands across seeds.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from ..envs.metrics import INDICATORS  # noqa: E402
from ..utils.io import atomic_write_text, json_safe  # noqa: E402
from .tables import LABELS  # noqa: E402

__all__ = ["find_evaluations", "load_evaluation", "group_evaluations", "method_cells", "format_cell",
           "build_report", "TABLE_ROWS", "METHOD_ORDER"]

EVALUATION_KIND = "fisher_rl.evaluation"

#: rows of Table 2 (+ the journal's algebraic connectivity).
TABLE_ROWS = (*INDICATORS, "algebraic_connectivity")

#: column order: baselines first, FISHER's stages last (unknown names follow alphabetically).
METHOD_ORDER = ("experts", "masac_cooperative", "masac_mixed", "masac_split", "masac", "gail", "madac", "maidac",
                "cql", "maigdt")

ROW_LABELS = {**{k: v[0] for k, v in LABELS.items()}, "algebraic_connectivity": "λ (algebraic connectivity)"}

#: x axes of training curves, in order of preference, and the training stage they belong to.
_CURVE_X = (("episodes", "episodes"), ("episode", "episodes"), ("updates", "updates"), ("update", "updates"),
            ("step", "updates"), ("frames", "frames"))
_STAGE_OF_X = {"episodes": "Stage 1 (online imitation)", "updates": "Stage 2 (offline RL)", "frames": "Training"}


# --------------------------------------------------------------------------- reading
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
            hits = sorted(p.rglob("evaluation.json"))
            if not hits:
                raise ValueError(f"{p}: no evaluation.json under this directory (run stage=evaluate first)")
            latest_of: dict = {}
            kept = [h for h in hits if not _superseded(h, latest_of)]
            if len(kept) < len(hits):
                print(f"{p}: skipped {len(hits) - len(kept)} evaluation(s) of earlier pipeline configs "
                      "(not in the latest pipeline.json of their work dir)")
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
        raise ValueError(f"{path}: not a readable evaluation.json ({type(exc).__name__}: {exc})") from None
    if not isinstance(ev, dict) or ev.get("kind") != EVALUATION_KIND:
        raise ValueError(f"{path}: not a fisher_rl evaluation (kind={ev.get('kind') if isinstance(ev, dict) else None!r})")
    missing = [k for k in ("method", "scenario", "n_agents", "summary") if k not in ev]
    if missing:
        raise ValueError(f"{path}: evaluation.json lacks {', '.join(missing)}")
    ev["_path"] = path
    return ev


def group_evaluations(evals: list[dict], group: bool = False) -> dict[tuple[str, int], list[dict]]:
    """``{(scenario, n_agents): [evaluations]}``; refuses several groups unless ``group``."""
    groups: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for ev in evals:
        groups[(str(ev["scenario"]), int(ev["n_agents"]))].append(ev)
    if len(groups) > 1 and not group:
        what = ", ".join(f"scenario {s} N={n} ({len(v)} file(s))" for (s, n), v in sorted(groups.items()))
        raise ValueError(f"evaluations of different scenarios or agent counts: {what}; "
                         f"pass stage.group=true for one table per (scenario, N)")
    return dict(sorted(groups.items()))


def _method_key(name: str):
    return (METHOD_ORDER.index(name), "") if name in METHOD_ORDER else (len(METHOD_ORDER), name)


def _by_method(evals: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = defaultdict(list)
    for ev in evals:
        out[str(ev["method"])].append(ev)
    return {m: sorted(out[m], key=lambda e: (e.get("seed") is None, e.get("seed") or 0, str(e["_path"])))
            for m in sorted(out, key=_method_key)}


def _seed_means(evals: list[dict], key: str) -> list[float | None]:
    """One value per training seed: that seed's evaluation mean (averaged over repeated evaluations)."""
    per_seed: dict = defaultdict(list)
    for ev in evals:
        entry = (ev["summary"] or {}).get(key)
        m = entry.get("mean") if isinstance(entry, dict) else None
        per_seed[ev.get("seed")].append(m)
    out = []
    for vals in per_seed.values():
        finite = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
        out.append(sum(finite) / len(finite) if finite else None)
    return out


def method_cells(evals: list[dict], rows=TABLE_ROWS) -> dict[str, dict[str, tuple[float, float, int] | None]]:
    """``{method: {row: (mean, std, n_seeds) or None}}`` across training seeds (population std).

    ``None``: no seed has a finite value (e.g. the minimum obstacle distance without obstacles,
    stored as ``null``)."""
    cells = {}
    for method, evs in _by_method(evals).items():
        cells[method] = {}
        for key in rows:
            vals = [v for v in _seed_means(evs, key) if v is not None]
            if not vals:
                cells[method][key] = None
                continue
            a = np.asarray(vals, dtype=float)
            cells[method][key] = (float(a.mean()), float(a.std()), len(vals))
    return cells


def format_cell(cell: tuple[float, float, int] | None, key: str) -> str:
    if cell is None:
        return "∞ (no obstacle)" if key == "min_obstacle_distance" else "—"
    unit = LABELS.get(key, (key, ""))[1]
    return f"{cell[0]:.2f} ± {cell[1]:.2f} {unit}".rstrip()


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


# --------------------------------------------------------------------------- figures
def _first_episode(ev: dict):
    """The first episode of an evaluation's MCAP file as a plot panel (None when absent)."""
    from ..data import DatasetError, read_dataset

    name = ev.get("dataset")
    if not name:
        return None
    path = Path(ev["_path"]).parent / name
    if not path.is_file():
        return None
    keys = ["episode", ("next", "agents", "position"), ("next", "target", "position")]
    try:
        td, meta = read_dataset(path, keys=keys, with_metadata=True)
    except DatasetError:
        return None
    ep = td.get("episode").reshape(-1)
    first = ep == ep[0]
    scen = meta.get("scenario") or {}
    return {
        "target_xy": td.get(("next", "target", "position"))[first].numpy(),
        "auv_xy": td.get(("next", "agents", "position"))[first].numpy(),
        "obstacles": scen.get("obstacles", meta.get("obstacles", [])),
        "d_safe": float(meta.get("d_safe", ev.get("d_safe", 8.0))),
        "path_xy": meta.get("target_path"),
    }


def _curve(metrics: dict):
    """``(x kind, x, y)`` of a training run's ``normalised_return`` (evaluations preferred)."""
    hist = metrics.get("history") or {}
    for part in ("evaluations", "episodes", "updates"):
        rows = [r for r in hist.get(part) or [] if isinstance(r, dict)
                and isinstance(r.get("normalised_return"), (int, float)) and math.isfinite(r["normalised_return"])]
        if len(rows) < 1:
            continue
        for xkey, kind in _CURVE_X:
            if all(isinstance(r.get(xkey), (int, float)) for r in rows):
                x = np.asarray([r[xkey] for r in rows], dtype=float)
                y = np.asarray([r["normalised_return"] for r in rows], dtype=float)
                order = np.argsort(x, kind="stable")
                return kind, x[order], y[order]
    return None


def _training_curves(evals: list[dict]) -> dict[str, dict[str, list]]:
    """``{x kind: {method: [(x, y) per seed]}}`` from the checkpoints' run directories."""
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    seen = set()
    for method, evs in _by_method(evals).items():
        for ev in evs:
            ck = ev.get("checkpoint")
            if not ck:
                continue
            metrics_path = Path(ck).parent / "metrics.json"
            if metrics_path in seen or not metrics_path.is_file():
                continue
            seen.add(metrics_path)
            try:
                curve = _curve(json.loads(metrics_path.read_text()))
            except (OSError, json.JSONDecodeError):
                continue
            if curve is not None:
                kind, x, y = curve
                out[kind][method].append((x, y))
    return {k: dict(v) for k, v in out.items()}


# --------------------------------------------------------------------------- the report
def _table_md(cells: dict) -> list[str]:
    methods = list(cells)
    lines = ["| indicator | " + " | ".join(methods) + " |", "| --- |" + " --- |" * len(methods)]
    for key in TABLE_ROWS:
        lines.append(f"| {ROW_LABELS.get(key, key)} | "
                     + " | ".join(format_cell(cells[m][key], key) for m in methods) + " |")
    return lines


def _runs_md(evals: list[dict], root: Path) -> list[str]:
    lines = ["| method | seeds | episodes per evaluation | reward | evaluations |", "| --- | --- | --- | --- | --- |"]
    for method, evs in _by_method(evals).items():
        seeds = sorted({e.get("seed") for e in evs}, key=lambda s: (s is None, s or 0))
        eps = sorted({e.get("n_episodes", len(e.get("rows", []))) for e in evs})
        rewards = sorted({str(e.get("reward", "?")) for e in evs})
        files = ", ".join(f"`{_rel(e['_path'], root)}`" for e in evs)
        lines.append(f"| {method} | {', '.join(map(str, seeds))} | {', '.join(map(str, eps))} | "
                     f"{', '.join(rewards)} | {files} |")
    return lines


def _rel(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def build_report(paths, out_dir, group: bool = False) -> Path:
    """Write ``report.md`` (+ ``report.json`` and PNG figures) into ``out_dir`` from the
    evaluations under ``paths``; returns the path of ``report.md``."""
    from .plots import plot_curves, plot_trajectory_panels

    files = find_evaluations(paths)
    if not files:
        raise ValueError("no evaluation.json files given")
    evals = [load_evaluation(f) for f in files]
    groups = group_evaluations(evals, group)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    md = ["# FISHER evaluation report", "",
          f"{len(evals)} evaluation(s) under `{root}`. Each cell is the mean ± std across training seeds "
          "of each seed's mean over its evaluation episodes (population std: a single seed shows ± 0.00; "
          "repeated evaluations of one seed are averaged first). Distances to obstacles are from the "
          "disc's edge; danger time counts seconds with an AUV closer than d_safe to one.", ""]
    summary: dict = {"groups": []}
    for (scen, n), evs in groups.items():
        tag = f"scenario{_slug(scen)}_n{n}"
        cells = method_cells(evs)
        md += [f"## Scenario {scen}, N = {n}", "", *_table_md(cells), "", "Runs:", "", *_runs_md(evs, root), ""]
        panels = []
        for method, mevs in _by_method(evs).items():
            for ev in mevs:  # first seed whose trajectories are readable
                panel = _first_episode(ev)
                if panel is not None:
                    panel["title"] = f"{method} (seed {ev.get('seed')})"
                    panels.append(panel)
                    break
        figures = []
        if panels:
            png = plot_trajectory_panels(panels, out_dir / f"trajectories_{tag}.png",
                                         title=f"Scenario {scen}, N = {n}: first evaluation episode")
            figures.append(png.name)
            md += ["### Trajectories", "", f"![trajectories, scenario {scen}, N = {n}]({png.name})", ""]
        curves = _training_curves(evs)
        if curves:
            md += ["### Training curves", ""]
            for kind in sorted(curves, key=lambda k: ("episodes", "updates", "frames").index(k)):
                stage = _STAGE_OF_X[kind]
                png = plot_curves(curves[kind], out_dir / f"curves_{tag}_{kind}.png", xlabel=kind,
                                  title=f"{stage}: scenario {scen}, N = {n} (mean ± std across seeds)")
                figures.append(png.name)
                md += [f"{stage}:", "", f"![{stage}]({png.name})", ""]
        summary["groups"].append({
            "scenario": scen, "n_agents": n, "figures": figures,
            "methods": {m: {k: (None if c is None else {"mean": c[0], "std": c[1], "n_seeds": c[2]})
                            for k, c in row.items()} for m, row in cells.items()},
            "evaluations": [_rel(e["_path"], root) for e in evs],
        })
    report = out_dir / "report.md"
    atomic_write_text(out_dir / "report.json", json.dumps(json_safe(summary), indent=2))
    atomic_write_text(report, "\n".join(md).rstrip() + "\n")
    return report
