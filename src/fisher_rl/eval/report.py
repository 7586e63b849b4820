"""The evaluation report: the paper's Table 2, IQM intervals, probabilities of improvement, budgets.

:func:`build_report` reads evaluations (a run directory's ``evaluation.json`` or a results
registry's ``evaluation_<suite>.json``, :mod:`fisher_rl.eval.results`), groups them by
(scenario, N, suite), and writes ``report.md``, ``report.json`` and PNG figures into ``out_dir``.
Per group:

* **Table 2**: rows are the six indicators and lambda, columns the methods; a cell is the mean ±
  std **across training seeds** of each seed's mean over its episodes (population std);
* **IQM with 95 % intervals** of every indicator and of the normalised return over all
  (seed x episode) runs (:mod:`fisher_rl.eval.statistics`), and ``intervals_<group>.png``;
* **probability of improvement** of the reference method (``fisher``, else ``maigdt``) over each
  other method, per indicator with a direction;
* **selection on validation**: per training seed, the kept checkpoint's validation score, where
  it lay on the curve, and where training ended;
* **budget**: what each column cost (:mod:`fisher_rl.budget`); a method that queried the expert
  online carries a † everywhere;
* ``trajectories_<group>.png``: one panel per method, its first seed's first episode (from the
  entry itself, or the evaluation's MCAP file);
* ``curves_<group>_<x>.png``: the validation curves of the training runs (from the entries, or the
  run directory's ``metrics.json``), mean ± std bands across seeds.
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

from ..budget import Budget  # noqa: E402
from ..envs.metrics import INDICATORS  # noqa: E402
from ..utils.io import atomic_write_text, json_safe  # noqa: E402
from .results import ENTRY_PREFIX, check_entry  # noqa: E402
from .statistics import iqm_interval, probability_of_improvement  # noqa: E402
from .tables import LABELS  # noqa: E402

__all__ = ["find_evaluations", "load_evaluation", "group_evaluations", "method_cells", "format_cell",
           "interval_cells", "improvement_cells", "selection_cells", "build_report", "TABLE_ROWS",
           "METHOD_ORDER", "HIGHER_IS_BETTER"]

EVALUATION_KIND = "fisher_rl.evaluation"

#: rows of Table 2 (+ the journal's algebraic connectivity).
TABLE_ROWS = (*INDICATORS, "algebraic_connectivity")

#: column order: the paper's FISHER first, then its stage 1, the baselines, the references last
#: (a variant ``<method>_<variant>``, e.g. ``fisher_nosn`` or ``madac_nosn``, follows its method;
#: other names come last, alphabetically).
METHOD_ORDER = ("fisher", "maigdt", "madac", "maidac", "cql", "gail", "masac_cooperative", "masac_mixed", "masac_split",
                "masac", "experts", "pursuit")

#: the rows of the interval table: the normalised return, then Table 2's
INTERVAL_ROWS = ("normalised_return", *TABLE_ROWS)

#: which way is better, for the probability of improvement (the target distances have no direction)
HIGHER_IS_BETTER = {"normalised_return": True, "min_obstacle_distance": True, "algebraic_connectivity": True,
                    "danger_time": False, "min_distance_std": False, "consistency_std": False}

#: the budget table's columns
_BUDGET_COLUMNS = (("env_frames", "env frames"), ("expert_episodes", "expert demos (episodes)"),
                   ("expert_frames", "expert demo frames"), ("expert_labels", "online expert labels"),
                   ("dataset_frames", "offline frames"), ("updates", "updates"), ("wall_s", "wall-clock"),
                   ("threads", "threads"))

ROW_LABELS = {**{k: v[0] for k, v in LABELS.items()}, "algebraic_connectivity": "λ (algebraic connectivity)",
              "normalised_return": "expert-normalised return"}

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
            hits = sorted({*p.rglob("evaluation.json"), *p.rglob(f"{ENTRY_PREFIX}_*.json")})
            if not hits:
                raise ValueError(f"{p}: no evaluation.json or registry entry under this directory "
                                 "(run stage=evaluate first)")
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
    if not isinstance(ev.get("suite"), dict):
        raise ValueError(f"{path}: an evaluation made before evaluation suites (on the unperturbed env, every "
                         "episode the same); re-evaluate its policy with stage=evaluate evaluate.suite=test")
    check_entry(path, ev)
    ev["_path"] = path
    return ev


def group_evaluations(evals: list[dict], group: bool = False) -> dict[tuple[str, int, str], list[dict]]:
    """``{(scenario, n_agents, suite): [evaluations]}``; refuses several groups unless ``group``."""
    groups: dict[tuple[str, int, str], list[dict]] = defaultdict(list)
    for ev in evals:
        groups[(str(ev["scenario"]), int(ev["n_agents"]), str(ev["suite"].get("name")))].append(ev)
    if len(groups) > 1 and not group:
        what = ", ".join(f"scenario {s} N={n} suite {u} ({len(v)} file(s), e.g. {v[0]['_path']})"
                         for (s, n, u), v in sorted(groups.items()))
        raise ValueError(f"evaluations of different scenarios, agent counts or suites: {what}; "
                         f"pass report.group=true for one table per (scenario, N, suite)")
    return dict(sorted(groups.items()))


def _method_key(name: str):
    if name in METHOD_ORDER:
        return METHOD_ORDER.index(name), ""
    bases = [m for m in METHOD_ORDER if name.startswith(f"{m}_")]
    if bases:  # a variant: right after its method (the longest matching name)
        return METHOD_ORDER.index(max(bases, key=len)), name
    return len(METHOD_ORDER), name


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


def _runs(evs: list[dict], key: str) -> list[list[float]]:
    """One list per training seed: that seed's per-episode values of ``key`` (``null``: not finite)."""
    per_seed: dict = defaultdict(list)
    for ev in evs:
        for row in ev.get("rows") or []:
            v = row.get(key)
            per_seed[ev.get("seed")].append(float("nan") if v is None else float(v))
    return list(per_seed.values())


def interval_cells(evals: list[dict], rows=INTERVAL_ROWS) -> dict[str, dict[str, tuple[float, float, float] | None]]:
    """``{method: {row: (IQM, low, high) or None}}`` over every (seed x episode) run."""
    return {m: {k: iqm_interval(_runs(evs, k)) for k in rows} for m, evs in _by_method(evals).items()}


def reference_method(methods) -> str | None:
    """The method the others are compared with: ``fisher``, else ``maigdt``."""
    return next((m for m in ("fisher", "maigdt") if m in methods), None)


def improvement_cells(evals: list[dict], reference: str) -> dict[str, dict[str, tuple[float, float, float] | None]]:
    """``{other method: {row: P(reference better), low, high}}`` for the rows with a direction."""
    by = _by_method(evals)
    ref = by[reference]
    return {m: {k: probability_of_improvement(_runs(ref, k), _runs(evs, k), higher=up)
                for k, up in HIGHER_IS_BETTER.items()}
            for m, evs in by.items() if m != reference}


def _budgets(evals: list[dict]) -> dict[str, dict]:
    """Per method: the mean over its seeds of each budget total, and whether it queried the expert."""
    out = {}
    for m, evs in _by_method(evals).items():
        totals = [Budget.from_record(e.get("budget")).total for e in evs]
        out[m] = {k: float(np.mean([t[k] for t in totals])) for k, _ in _BUDGET_COLUMNS}
        out[m]["online"] = any(e.get("online_expert_queries") for e in evs)
        out[m]["reference"] = all(e.get("algo") in ("experts", "pursuit") for e in evs)
    return out


def _selection_x(point: dict) -> tuple[str, float] | None:
    """Where a training point lies: its env frames, else (an offline stage) its updates."""
    for key in ("frames", "updates"):
        v = point.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
            return key, float(v)
    return None


def selection_cells(evals: list[dict]) -> dict[str, list[dict]]:
    """``{method: [per seed: {seed, score, at, end, danger_time}]}``: the checkpoint each training run
    kept on its validation suite, its score there, where it lay on the curve and where the curve
    ended (the budget actually trained); methods without a selection (the references) are left out.

    ``at``/``end`` are ``(x kind, x)``, frames for online training and updates for offline;
    ``danger_time`` is that of the kept point, where its curve recorded one."""
    out: dict[str, list[dict]] = {}
    for method, evs in _by_method(evals).items():
        rows = []
        for ev in evs:
            sel = ev.get("selection") or {}
            score = sel.get("score")
            if not isinstance(score, (int, float)) or not math.isfinite(float(score)):
                continue
            at_point = sel.get("at") or {}
            curve = [r for r in ev.get("validation_curve") or [] if isinstance(r, dict)]
            kept = next((r for r in curve if all(r.get(k) == v for k, v in at_point.items())), None)
            danger = None if kept is None else kept.get("danger_time")
            rows.append({"seed": ev.get("seed"), "score": float(score), "at": _selection_x(at_point),
                         "end": _selection_x(curve[-1]) if curve else None,
                         "danger_time": float(danger) if isinstance(danger, (int, float)) else None})
        if rows:
            out[method] = rows
    return out


def _fmt_x(x: tuple[str, float] | None) -> str:
    if x is None:
        return "—"
    kind, v = x
    return f"{v / 1000:g} k frames" if kind == "frames" else f"{v:,.0f} updates"


def _selection_md(cells: dict[str, list[dict]], names: dict) -> list[str]:
    lines = ["| method | seeds | validation score of the kept checkpoint (mean) | kept at | its validation danger time "
             "| training ended at |", "| --- | --- | --- | --- | --- | --- |"]
    for m, rows in cells.items():
        scores = [r["score"] for r in rows]
        seeds = ", ".join("—" if r["seed"] is None else str(r["seed"]) for r in rows)
        danger = " / ".join("—" if r["danger_time"] is None else f"{r['danger_time']:.1f} s" for r in rows)
        lines.append(f"| {names.get(m, m)} | {seeds} | {' / '.join(f'{v:.2f}' for v in scores)} "
                     f"({float(np.mean(scores)):.2f}) | {' / '.join(_fmt_x(r['at']) for r in rows)} | {danger} | "
                     f"{' / '.join(_fmt_x(r['end']) for r in rows)} |")
    return lines


def format_cell(cell: tuple[float, float, int] | None, key: str) -> str:
    if cell is None:
        return "∞ (no obstacle)" if key == "min_obstacle_distance" else "—"
    unit = LABELS.get(key, (key, ""))[1]
    return f"{cell[0]:.2f} ± {cell[1]:.2f} {unit}".rstrip()


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


# --------------------------------------------------------------------------- figures
def _first_episode(ev: dict):
    """The first episode of an evaluation as a plot panel: from the entry's own ``trajectory``,
    else from its MCAP file (None when neither is there)."""
    from ..data import DatasetError, read_dataset

    tr = ev.get("trajectory")
    if isinstance(tr, dict) and tr.get("auvs"):
        return {"target_xy": np.asarray(tr["target"], dtype=float), "auv_xy": np.asarray(tr["auvs"], dtype=float),
                "obstacles": tr.get("obstacles", []), "d_safe": float(tr.get("d_safe", ev.get("d_safe", 8.0))),
                "path_xy": tr.get("path")}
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
    """``(x kind, x, y)`` of evaluation rows: their ``score`` (the validation score), else ``normalised_return``."""
    for ykey in ("score", "normalised_return"):
        ok = [r for r in rows if isinstance(r, dict) and isinstance(r.get(ykey), (int, float))
              and not isinstance(r.get(ykey), bool) and math.isfinite(r[ykey])]
        if not ok:
            continue
        for xkey, kind in _CURVE_X:
            if all(isinstance(r.get(xkey), (int, float)) and r.get(xkey, -1) >= 0 for r in ok):
                x = np.asarray([r[xkey] for r in ok], dtype=float)
                y = np.asarray([r[ykey] for r in ok], dtype=float)
                order = np.argsort(x, kind="stable")
                return kind, x[order], y[order]
    return None


def _curve(metrics: dict):
    """``(x kind, x, y)`` of a training run's validation curve (evaluations preferred to episodes)."""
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
    for method, evs in _by_method(evals).items():
        for ev in evs:
            if ev.get("validation_curve"):  # the entry's own copy (a registry holds no metrics.json)
                key = (method, ev.get("seed"), ev.get("config_hash"))
                curve = _curve_of_rows(ev["validation_curve"])
                if key not in seen and curve is not None:
                    seen.add(key)
                    out[curve[0]][method].append(curve[1:])
                continue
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
def _names(methods, budgets: dict) -> dict[str, str]:
    """Column names: a † marks a method that queried the expert online."""
    return {m: f"{m} †" if budgets.get(m, {}).get("online") else m for m in methods}


def _table_md(cells: dict, names: dict) -> list[str]:
    methods = list(cells)
    lines = ["| indicator | " + " | ".join(names[m] for m in methods) + " |", "| --- |" + " --- |" * len(methods)]
    for key in TABLE_ROWS:
        lines.append(f"| {ROW_LABELS.get(key, key)} | "
                     + " | ".join(format_cell(cells[m][key], key) for m in methods) + " |")
    return lines


def _interval_md(cells: dict, names: dict) -> list[str]:
    methods = list(cells)
    lines = ["| indicator | " + " | ".join(names[m] for m in methods) + " |", "| --- |" + " --- |" * len(methods)]
    for key in INTERVAL_ROWS:
        unit = LABELS.get(key, (key, ""))[1]
        row = []
        for m in methods:
            c = cells[m].get(key)
            row.append("∞ (no obstacle)" if c is None and key == "min_obstacle_distance" else
                       "—" if c is None else f"{c[0]:.2f} [{c[1]:.2f}, {c[2]:.2f}] {unit}".rstrip())
        lines.append(f"| {ROW_LABELS.get(key, key)} | " + " | ".join(row) + " |")
    return lines


def _improvement_md(cells: dict, reference: str, names: dict) -> list[str]:
    keys = list(HIGHER_IS_BETTER)
    lines = ["| against | " + " | ".join(f"{ROW_LABELS.get(k, k)} ({'higher' if HIGHER_IS_BETTER[k] else 'lower'})"
                                         for k in keys) + " |", "| --- |" + " --- |" * len(keys)]
    for m, row in cells.items():
        vals = ["—" if row[k] is None else f"{row[k][0]:.2f} [{row[k][1]:.2f}, {row[k][2]:.2f}]" for k in keys]
        lines.append(f"| {names[m]} | " + " | ".join(vals) + " |")
    return lines


def _fmt_count(key: str, v: float) -> str:
    if key == "wall_s":
        return "—" if not v else f"{int(v // 3600)} h {int(v % 3600 // 60):02d} min" if v >= 3600 else f"{v / 60:.1f} min"
    return f"{v:,.0f}"


def _budget_md(budgets: dict, names: dict) -> list[str]:
    lines = ["| method | " + " | ".join(lbl for _, lbl in _BUDGET_COLUMNS) + " |",
             "| --- |" + " --- |" * len(_BUDGET_COLUMNS)]
    for m, b in budgets.items():
        if b["reference"]:
            lines.append(f"| {names[m]} | " + " | ".join(["—"] * len(_BUDGET_COLUMNS)) + " |")
            continue
        lines.append(f"| {names[m]} | " + " | ".join(_fmt_count(k, b[k]) for k, _ in _BUDGET_COLUMNS) + " |")
    return lines


def _runs_md(evals: list[dict], root: Path) -> list[str]:
    lines = ["| method | seeds | episodes per evaluation | reward | evaluations |", "| --- | --- | --- | --- | --- |"]
    for method, evs in _by_method(evals).items():
        seeds = sorted({e.get("seed") for e in evs}, key=lambda s: (s is None, s or 0))
        eps = sorted({e.get("n_episodes", len(e.get("rows", []))) for e in evs})
        rewards = sorted({str(e.get("reward", "?")) for e in evs})
        files = ", ".join(f"`{_rel(e['_path'], root)}`" for e in evs)
        lines.append(f"| {method} | {', '.join('—' if s is None else str(s) for s in seeds)} | "
                     f"{', '.join(map(str, eps))} | {', '.join(rewards)} | {files} |")
    return lines


def _rel(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def _suite_line(evs: list[dict]) -> str:
    s = evs[0]["suite"]
    pert = ", ".join(f"{k} {v:g}" for k, v in (s.get("perturbation") or {}).items())
    return (f"Suite `{s.get('name')}` ({s.get('purpose')}): {s.get('episodes')} episodes per evaluation, seed "
            f"{s.get('seed')}; per episode: {pert or 'no perturbation'}.")


def _validation_suite(evs: list[dict]) -> str:
    names = sorted({str((e.get("selection") or {}).get("suite", {}).get("name")) for e in evs
                    if (e.get("selection") or {}).get("suite")})
    return ", ".join(names) or "validation"


def _shown(root: Path) -> str:
    """``root`` as the report names it: relative to the working directory when inside it (a report
    made from the repository root reads the same in every checkout), else as it is."""
    try:
        return str(root.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(root)


def build_report(paths, out_dir, group: bool = False) -> Path:
    """Write ``report.md`` (+ ``report.json`` and PNG figures) into ``out_dir`` from the
    evaluations under ``paths``; returns the path of ``report.md``."""
    from .plots import plot_curves, plot_intervals, plot_trajectory_panels

    files = find_evaluations(paths)
    if not files:
        raise ValueError("no evaluation.json files given")
    evals = [load_evaluation(f) for f in files]
    groups = group_evaluations(evals, group)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    md = ["# FISHER evaluation report", "",
          f"{len(evals)} evaluation(s) under `{_shown(root)}`.", "",
          "* **Table 2** (the paper's layout): each cell is the mean ± std across training seeds of each seed's "
          "mean over its evaluation episodes (population std: a single seed shows ± 0.00).",
          "* **IQM [95 % CI]**: the interquartile mean over every (seed × episode) run, with a 95 % percentile "
          "interval from 2,000 bootstrap resamples stratified by training seed (fixed random state).",
          "* **P(reference better)**: the probability that a run of the reference method beats a run of the "
          "other one (ties count half), with its 95 % interval.",
          "* **Budget**: means over seeds; † marks a method that queried the expert online (its stage 2 is not "
          "offline).",
          "", "Distances to obstacles are from the disc's edge; danger time counts seconds with an AUV closer "
          "than d_safe to one.", ""]
    summary: dict = {"groups": []}
    for (scen, n, suite), evs in groups.items():
        tag = f"scenario{_slug(scen)}_n{n}_{_slug(suite)}"
        cells = method_cells(evs)
        intervals = interval_cells(evs)
        budgets = _budgets(evs)
        names = _names(cells, budgets)
        ref = reference_method(cells)
        poi = improvement_cells(evs, ref) if ref is not None and len(cells) > 1 else {}
        md += [f"## Scenario {scen}, N = {n}, suite {suite}", "", _suite_line(evs), "",
               "### Table 2 (mean ± std across seeds)", "", *_table_md(cells, names), "",
               "### IQM [95 % CI] over all runs", "", *_interval_md(intervals, names), ""]
        figures = []
        png = plot_intervals(intervals, [(k, ROW_LABELS.get(k, k)) for k in INTERVAL_ROWS],
                             out_dir / f"intervals_{tag}.png",
                             title=f"Scenario {scen}, N = {n}, suite {suite}: IQM and 95 % interval")
        figures.append(png.name)
        md += [f"![IQM intervals]({png.name})", ""]
        if poi:
            md += [f"### P({ref} better than …) [95 % CI]", "", *_improvement_md(poi, ref, names), ""]
        selection = selection_cells(evs)
        if selection:
            md += ["### Selection on validation", "",
                   f"Each training run keeps the checkpoint with the best score on suite "
                   f"`{_validation_suite(evs)}`; per seed, in seed order:", "",
                   *_selection_md(selection, names), ""]
        md += ["### Budget", "", *_budget_md(budgets, names), "", "Runs:", "", *_runs_md(evs, root), ""]
        panels = []
        for method, mevs in _by_method(evs).items():
            for ev in mevs:  # first seed whose trajectories are readable
                panel = _first_episode(ev)
                if panel is not None:
                    panel["title"] = f"{method}" + ("" if ev.get("seed") is None else f" (seed {ev.get('seed')})")
                    panels.append(panel)
                    break
        if panels:
            png = plot_trajectory_panels(panels, out_dir / f"trajectories_{tag}.png",
                                         title=f"Scenario {scen}, N = {n}: first episode of suite {suite}")
            figures.append(png.name)
            md += ["### Trajectories", "", f"![trajectories, scenario {scen}, N = {n}]({png.name})", ""]
        curves = _training_curves(evs)
        if curves:
            md += ["### Validation curves", ""]
            for kind in sorted(curves, key=lambda k: ("episodes", "updates", "frames").index(k)):
                stage = _STAGE_OF_X[kind]
                png = plot_curves(curves[kind], out_dir / f"curves_{tag}_{kind}.png", xlabel=kind,
                                  ylabel="validation score (normalised return)",
                                  title=f"{stage}: scenario {scen}, N = {n} (mean ± std across seeds)")
                figures.append(png.name)
                md += [f"{stage}:", "", f"![{stage}]({png.name})", ""]
        summary["groups"].append({
            "scenario": scen, "n_agents": n, "suite": suite, "figures": figures, "reference": ref,
            "methods": {m: {k: (None if c is None else {"mean": c[0], "std": c[1], "n_seeds": c[2]})
                            for k, c in row.items()} for m, row in cells.items()},
            "iqm": {m: {k: (None if c is None else {"iqm": c[0], "low": c[1], "high": c[2]}) for k, c in row.items()}
                    for m, row in intervals.items()},
            "probability_of_improvement": {m: {k: (None if c is None else {"p": c[0], "low": c[1], "high": c[2]})
                                               for k, c in row.items()} for m, row in poi.items()},
            "budget": budgets,
            "selection": selection,
            "evaluations": [_rel(e["_path"], root) for e in evs],
        })
    report = out_dir / "report.md"
    atomic_write_text(out_dir / "report.json", json.dumps(json_safe(summary), indent=2))
    atomic_write_text(report, "\n".join(md).rstrip() + "\n")
    return report
