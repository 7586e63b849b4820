"""The evaluation report: the paper's Table 2, IQM intervals, probabilities of improvement, budgets.

:func:`build_report` reads evaluations (:mod:`fisher_rl.eval.evaluations`), groups them by
(scenario, N, suite), and writes ``report.md``, ``report.json`` and PNG figures into ``out_dir``.
Per group, the tables of :mod:`fisher_rl.eval.report_tables`:

* **Table 2**: rows are the six indicators and lambda, columns the methods; a cell is the mean ±
  std **across training seeds** of each seed's mean over its episodes (population std);
* **IQM with 95 % intervals** of every indicator and of the normalised return over all
  (seed x episode) runs (:mod:`fisher_rl.eval.statistics`), and ``intervals_<group>.png``;
* **probability of improvement** of the reference method (``fisher``, else ``maigdt``) over each
  other method, per indicator with a direction;
* **selection on validation**: per training seed, the kept checkpoint's validation score, where
  it lay on the curve, the best danger-free evaluation, and where training ended;
* **budget**: what each column cost (:mod:`fisher_rl.budget`); a method that queried the expert
  online carries a † everywhere;

and its figures:

* ``trajectories_<group>.png``: one panel per method, its first seed's first episode (from the
  entry itself, or the evaluation's MCAP file);
* ``curves_<group>_<x>.png``: the validation curves of the training runs (from the entries, or the
  run directory's ``metrics.json``), mean ± std bands across seeds.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from ..data import DatasetError, read_dataset  # noqa: E402
from ..utils.io import atomic_write_text, json_safe  # noqa: E402
from .evaluations import find_evaluations, group_evaluations, load_evaluation  # noqa: E402
from .plots import plot_curves, plot_intervals, plot_trajectory_panels  # noqa: E402
from .report_tables import (  # noqa: E402
    INTERVAL_ROWS,
    ROW_LABELS,
    budget_cells,
    budget_md,
    by_method,
    column_names,
    improvement_cells,
    improvement_md,
    interval_cells,
    interval_md,
    method_cells,
    reference_method,
    relative,
    runs_md,
    selection_cells,
    selection_md,
    slug,
    suite_line,
    table_md,
    validation_suite_names,
)
from .statistics import INTERVAL_METHOD, RESAMPLES  # noqa: E402

__all__ = ["build_report"]

#: x axes of training curves, in order of preference, and the training stage they belong to.
_CURVE_X = (
    ("episodes", "episodes"),
    ("episode", "episodes"),
    ("updates", "updates"),
    ("update", "updates"),
    ("step", "updates"),
    ("frames", "frames"),
)
_STAGE_OF_X = {
    "episodes": "Stage 1 (online imitation)",
    "updates": "Stage 2 (offline RL)",
    "frames": "Training",
}


# --------------------------------------------------------------------------- figures
def _first_episode(ev: dict):
    """The first episode of an evaluation as a plot panel: from the entry's own ``trajectory``,
    else from its MCAP file (None when neither is there)."""
    tr = ev.get("trajectory")
    if isinstance(tr, dict) and tr.get("auvs"):
        return {
            "target_xy": np.asarray(tr["target"], dtype=float),
            "auv_xy": np.asarray(tr["auvs"], dtype=float),
            "obstacles": tr.get("obstacles", []),
            "d_safe": float(tr.get("d_safe", ev.get("d_safe", 8.0))),
            "path_xy": tr.get("path"),
        }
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


def _curve_of_rows(rows: list) -> tuple | None:
    """``(x kind, x, y)`` of evaluation rows: their ``score`` (the validation score), else
    ``normalised_return``, against the first counter of :data:`_CURVE_X` that the run advanced.
    An offline run's rows also carry ``episodes`` and ``frames``, at 0 throughout: its x is
    ``updates``, and the curve is a stage-2 one."""
    for ykey in ("score", "normalised_return"):
        ok = [
            r
            for r in rows
            if isinstance(r, dict)
            and isinstance(r.get(ykey), (int, float))
            and not isinstance(r.get(ykey), bool)
            and math.isfinite(r[ykey])
        ]
        if not ok:
            continue
        for xkey, kind in _CURVE_X:
            if all(
                isinstance(r.get(xkey), (int, float)) and r.get(xkey, -1) >= 0 for r in ok
            ) and any(r[xkey] > 0 for r in ok):
                x = np.asarray([r[xkey] for r in ok], dtype=float)
                y = np.asarray([r[ykey] for r in ok], dtype=float)
                order = np.argsort(x, kind="stable")
                return kind, x[order], y[order]
    return None


def _curve(metrics: dict):
    """``(x kind, x, y)`` of a training run's validation curve (evaluations
    preferred to episodes)."""
    hist = metrics.get("history") or {}
    for part in ("evaluations", "episodes", "updates"):
        c = _curve_of_rows(hist.get(part) or [])
        if c is not None:
            return c
    return None


def _training_curves(evals: list[dict]) -> dict[str, dict[str, list]]:
    """``{x kind: {method: [(x, y) per seed]}}`` from the checkpoints' run directories."""
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    seen = set()
    for method, evs in by_method(evals).items():
        for ev in evs:
            if ev.get("validation_curve"):
                # the entry's own copy (a registry holds no metrics.json)
                key = (method, ev.get("seed"), ev.get("config_hash"))
                curve = _curve_of_rows(ev["validation_curve"])
                if key not in seen and curve is not None:
                    seen.add(key)
                    out[curve[0]][method].append(curve[1:])
                continue
            ck = ev.get("checkpoint")
            if not ck:
                continue
            if not Path(ck).is_absolute() and "run" in ev:  # a registry entry's, relative to it
                ck = Path(ev["_path"]).parent.parent / ck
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
def _shown(root: Path, out_dir: Path) -> str:
    """``root`` as the report names it, never as an absolute path (a report reads the same on every
    machine): relative to the working directory when inside it (a report made from the repository
    root), else relative to the report's own directory."""
    try:
        return str(root.relative_to(Path.cwd().resolve()))
    except ValueError:
        return os.path.relpath(root, out_dir.resolve())


def build_report(paths, out_dir, group: bool = False) -> Path:
    """Write ``report.md`` (+ ``report.json`` and PNG figures) into ``out_dir`` from the
    evaluations under ``paths``; returns the path of ``report.md``."""
    files = find_evaluations(paths)
    if not files:
        raise ValueError("no evaluation.json files given")
    evals = [load_evaluation(f) for f in files]
    groups = group_evaluations(evals, group)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    md = [
        "# FISHER evaluation report",
        "",
        f"{len(evals)} evaluation(s) under `{_shown(root, out_dir)}`.",
        "",
        "* **Table 2** (the paper's layout): each cell is the mean ± std across training seeds of "
        "each seed's mean over its evaluation episodes (population std: a "
        "single seed shows ± 0.00).",
        "* **IQM [95 % CI]**: the interquartile mean over every (seed × episode) run, with a 95 % "
        f"percentile interval from {RESAMPLES:,} resamples of a {INTERVAL_METHOD} (fixed random "
        "state): the interval includes seed-to-seed variation.",
        "* **P(reference better)**: the probability that a run of the reference method beats a "
        "run of the other one (ties count half), with its 95 % interval from the same "
        "two-level resampling of both.",
        "* **Budget**: means over seeds; † marks a method that queried the expert online (its "
        "stage 2 is not offline).",
        "",
        "Distances to obstacles are from the disc's edge; danger time counts seconds with an AUV "
        "closer than d_safe to one.",
        "",
    ]
    summary: dict = {"groups": []}
    for (scen, n, suite), evs in groups.items():
        tag = f"scenario{slug(scen)}_n{n}_{slug(suite)}"
        cells = method_cells(evs)
        intervals = interval_cells(evs)
        budgets = budget_cells(evs)
        names = column_names(cells, budgets)
        ref = reference_method(cells)
        poi = improvement_cells(evs, ref) if ref is not None and len(cells) > 1 else {}
        md += [
            f"## Scenario {scen}, N = {n}, suite {suite}",
            "",
            suite_line(evs),
            "",
            "### Table 2 (mean ± std across seeds)",
            "",
            *table_md(cells, names),
            "",
            "### IQM [95 % CI] over all runs",
            "",
            *interval_md(intervals, names),
            "",
        ]
        figures = []
        png = plot_intervals(
            intervals,
            [(k, ROW_LABELS.get(k, k)) for k in INTERVAL_ROWS],
            out_dir / f"intervals_{tag}.png",
            title=f"Scenario {scen}, N = {n}, suite {suite}: IQM and 95 % interval",
        )
        figures.append(png.name)
        md += [f"![IQM intervals]({png.name})", ""]
        if poi:
            md += [
                f"### P({ref} better than …) [95 % CI]",
                "",
                *improvement_md(poi, ref, names),
                "",
            ]
        selection = selection_cells(evs)
        if selection:
            md += [
                "### Selection on validation",
                "",
                f"Each training run keeps the checkpoint with the best score on suite "
                f"`{validation_suite_names(evs)}`; per seed, in seed order:",
                "",
                *selection_md(selection, names),
                "",
            ]
        md += [
            "### Budget",
            "",
            *budget_md(budgets, names),
            "",
            "Runs:",
            "",
            *runs_md(evs, root),
            "",
        ]
        panels = []
        for method, mevs in by_method(evs).items():
            for ev in mevs:  # first seed whose trajectories are readable
                panel = _first_episode(ev)
                if panel is not None:
                    panel["title"] = f"{method}" + (
                        "" if ev.get("seed") is None else f" (seed {ev.get('seed')})"
                    )
                    panels.append(panel)
                    break
        if panels:
            png = plot_trajectory_panels(
                panels,
                out_dir / f"trajectories_{tag}.png",
                title=f"Scenario {scen}, N = {n}: first episode of suite {suite}",
            )
            figures.append(png.name)
            md += [
                "### Trajectories",
                "",
                f"![trajectories, scenario {scen}, N = {n}]({png.name})",
                "",
            ]
        curves = _training_curves(evs)
        if curves:
            md += ["### Validation curves", ""]
            for kind in sorted(curves, key=lambda k: ("episodes", "updates", "frames").index(k)):
                stage = _STAGE_OF_X[kind]
                png = plot_curves(
                    curves[kind],
                    out_dir / f"curves_{tag}_{kind}.png",
                    xlabel=kind,
                    ylabel="validation score (normalised return)",
                    title=f"{stage}: scenario {scen}, N = {n} (mean ± std across seeds)",
                )
                figures.append(png.name)
                md += [f"{stage}:", "", f"![{stage}]({png.name})", ""]
        summary["groups"].append(
            {
                "scenario": scen,
                "n_agents": n,
                "suite": suite,
                "figures": figures,
                "reference": ref,
                "methods": {
                    m: {
                        k: (None if c is None else {"mean": c[0], "std": c[1], "n_seeds": c[2]})
                        for k, c in row.items()
                    }
                    for m, row in cells.items()
                },
                "iqm": {
                    m: {
                        k: (None if c is None else {"iqm": c[0], "low": c[1], "high": c[2]})
                        for k, c in row.items()
                    }
                    for m, row in intervals.items()
                },
                "probability_of_improvement": {
                    m: {
                        k: (None if c is None else {"p": c[0], "low": c[1], "high": c[2]})
                        for k, c in row.items()
                    }
                    for m, row in poi.items()
                },
                "budget": budgets,
                "selection": selection,
                "evaluations": [relative(e["_path"], root) for e in evs],
            }
        )
    report = out_dir / "report.md"
    atomic_write_text(out_dir / "report.json", json.dumps(json_safe(summary), indent=2))
    atomic_write_text(report, "\n".join(md).rstrip() + "\n")
    return report
