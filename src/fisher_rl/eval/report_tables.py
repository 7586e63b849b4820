"""The report's tables: their cells, computed from evaluations, and their markdown.

* :func:`method_cells`: Table 2, mean ± std across training seeds of each seed's mean;
* :func:`interval_cells`: IQM [95 % CI] over every (seed × episode) run;
* :func:`improvement_cells`: the probability that the reference method beats each other one;
* :func:`selection_cells`: per training seed, the checkpoint kept on validation and where, and the
  best evaluation with no danger time;
* :func:`budget_cells`: what each column cost (:mod:`fisher_rl.budget`).

Columns follow :data:`METHOD_ORDER`: the paper's FISHER first, a variant right after its method.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..budget import Budget
from ..envs.metrics import INDICATORS
from .statistics import iqm_interval, probability_of_improvement
from .tables import LABELS

__all__ = [
    "TABLE_ROWS",
    "METHOD_ORDER",
    "INTERVAL_ROWS",
    "HIGHER_IS_BETTER",
    "ROW_LABELS",
    "method_key",
    "by_method",
    "method_cells",
    "interval_cells",
    "reference_method",
    "improvement_cells",
    "budget_cells",
    "selection_cells",
    "format_cell",
    "column_names",
    "table_md",
    "interval_md",
    "improvement_md",
    "selection_md",
    "budget_md",
    "runs_md",
    "suite_line",
    "validation_suite_names",
    "relative",
    "slug",
]

#: rows of Table 2 (+ the journal's algebraic connectivity).
TABLE_ROWS = (*INDICATORS, "algebraic_connectivity")

#: column order: the paper's FISHER first, then its stage 1, the baselines, the references last
#: (a variant ``<method>_<variant>``, e.g. ``fisher_nosn`` or ``madac_nosn``, follows its method;
#: other names come last, alphabetically).
METHOD_ORDER = (
    "fisher",
    "maigdt",
    "madac",
    "maidac",
    "cql",
    "gail",
    "masac_cooperative",
    "masac_mixed",
    "masac_split",
    "masac",
    "experts",
    "pursuit",
)

#: the rows of the interval table: the normalised return, then Table 2's
INTERVAL_ROWS = ("normalised_return", *TABLE_ROWS)

#: which way is better, for the probability of improvement (the target distances have no direction)
HIGHER_IS_BETTER = {
    "normalised_return": True,
    "min_obstacle_distance": True,
    "algebraic_connectivity": True,
    "danger_time": False,
    "min_distance_std": False,
    "consistency_std": False,
}

#: the budget table's columns
_BUDGET_COLUMNS = (
    ("env_frames", "env frames"),
    ("expert_episodes", "expert demos (episodes)"),
    ("expert_frames", "expert demo frames"),
    ("expert_labels", "online expert labels"),
    ("dataset_frames", "offline frames"),
    ("updates", "updates"),
    ("wall_s", "wall-clock"),
    ("threads", "threads"),
)

ROW_LABELS = {
    **{k: v[0] for k, v in LABELS.items()},
    "algebraic_connectivity": "λ (algebraic connectivity)",
    "normalised_return": "expert-normalised return",
}


def method_key(name: str):
    if name in METHOD_ORDER:
        return METHOD_ORDER.index(name), ""
    bases = [m for m in METHOD_ORDER if name.startswith(f"{m}_")]
    if bases:  # a variant: right after its method (the longest matching name)
        return METHOD_ORDER.index(max(bases, key=len)), name
    return len(METHOD_ORDER), name


def by_method(evals: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = defaultdict(list)
    for ev in evals:
        out[str(ev["method"])].append(ev)
    return {
        m: sorted(
            out[m], key=lambda e: (e.get("seed") is None, e.get("seed") or 0, str(e["_path"]))
        )
        for m in sorted(out, key=method_key)
    }


def _seed_means(evals: list[dict], key: str) -> list[float | None]:
    """One value per training seed: that seed's evaluation mean (averaged over
    repeated evaluations)."""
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


def method_cells(
    evals: list[dict], rows=TABLE_ROWS
) -> dict[str, dict[str, tuple[float, float, int] | None]]:
    """``{method: {row: (mean, std, n_seeds) or None}}`` across training seeds (population std).

    ``None``: no seed has a finite value (e.g. the minimum obstacle distance without obstacles,
    stored as ``null``)."""
    cells = {}
    for method, evs in by_method(evals).items():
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
    """One list per training seed: that seed's per-episode values of ``key``
    (``null``: not finite)."""
    per_seed: dict = defaultdict(list)
    for ev in evs:
        for row in ev.get("rows") or []:
            v = row.get(key)
            per_seed[ev.get("seed")].append(float("nan") if v is None else float(v))
    return list(per_seed.values())


def interval_cells(
    evals: list[dict], rows=INTERVAL_ROWS
) -> dict[str, dict[str, tuple[float, float, float] | None]]:
    """``{method: {row: (IQM, low, high) or None}}`` over every (seed x episode) run."""
    return {
        m: {k: iqm_interval(_runs(evs, k)) for k in rows} for m, evs in by_method(evals).items()
    }


def reference_method(methods) -> str | None:
    """The method the others are compared with: ``fisher``, else ``maigdt``."""
    return next((m for m in ("fisher", "maigdt") if m in methods), None)


def improvement_cells(
    evals: list[dict], reference: str
) -> dict[str, dict[str, tuple[float, float, float] | None]]:
    """``{other method: {row: P(reference better), low, high}}`` for the rows with a direction."""
    by = by_method(evals)
    ref = by[reference]
    return {
        m: {
            k: probability_of_improvement(_runs(ref, k), _runs(evs, k), higher=up)
            for k, up in HIGHER_IS_BETTER.items()
        }
        for m, evs in by.items()
        if m != reference
    }


def budget_cells(evals: list[dict]) -> dict[str, dict]:
    """Per method: the mean over its seeds of each budget total, and whether
    it queried the expert."""
    out = {}
    for m, evs in by_method(evals).items():
        totals = [Budget.from_record(e.get("budget")).total for e in evs]
        out[m] = {k: float(np.mean([t[k] for t in totals])) for k, _ in _BUDGET_COLUMNS}
        out[m]["online"] = any(e.get("online_expert_queries") for e in evs)
        out[m]["reference"] = all(e.get("algo") in ("experts", "pursuit") for e in evs)
    return out


def selection_x(point: dict) -> tuple[str, float] | None:
    """Where a training point lies: its env frames, else (an offline stage) its updates."""
    for key in ("frames", "updates"):
        v = point.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0:
            return key, float(v)
    return None


def best_danger_free(curve: list[dict]) -> dict | None:
    """The best-scoring validation evaluation with no time inside d_safe (the first of equal
    scores); None when there is none or the curve records no danger time."""
    safe = [
        r for r in curve if r.get("danger_time") == 0 and isinstance(r.get("score"), (int, float))
    ]
    return max(safe, key=lambda r: r["score"]) if safe else None


def selection_cells(evals: list[dict]) -> dict[str, list[dict]]:
    """``{method: [per seed: {seed, score, at, end, danger_time, safe}]}``: the checkpoint each
    training run kept on its validation suite, its score there, where it lay on the curve and where
    the curve ended (the budget actually trained); methods without a selection (the
    references) are left out.

    ``at``/``end`` are ``(x kind, x)``, frames for online training and updates for offline;
    ``danger_time`` is that of the kept point, where its curve recorded one. ``safe`` is the best
    evaluation with no time inside d_safe, ``{score, at}`` (None: there was none, or the curve
    records no danger time): whether selecting on safety first had a tracking policy to keep."""
    out: dict[str, list[dict]] = {}
    for method, evs in by_method(evals).items():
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
            best_safe = best_danger_free(curve)
            rows.append(
                {
                    "seed": ev.get("seed"),
                    "score": float(score),
                    "at": selection_x(at_point),
                    "end": selection_x(curve[-1]) if curve else None,
                    "danger_time": float(danger) if isinstance(danger, (int, float)) else None,
                    "safe": None
                    if best_safe is None
                    else {"score": float(best_safe["score"]), "at": selection_x(best_safe)},
                }
            )
        if rows:
            out[method] = rows
    return out


def _fmt_x(x: tuple[str, float] | None) -> str:
    if x is None:
        return "—"
    kind, v = x
    return f"{v / 1000:g} k frames" if kind == "frames" else f"{v:,.0f} updates"


def selection_md(cells: dict[str, list[dict]], names: dict) -> list[str]:
    lines = [
        "| method | seeds | validation score of the kept checkpoint (mean) | kept at | its "
        "validation danger time | best danger-free evaluation | training ended at |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, rows in cells.items():
        scores = [r["score"] for r in rows]
        seeds = ", ".join("—" if r["seed"] is None else str(r["seed"]) for r in rows)
        danger = " / ".join(
            "—" if r["danger_time"] is None else f"{r['danger_time']:.1f} s" for r in rows
        )
        safe = " / ".join(
            "—"
            if r.get("safe") is None
            else f"{r['safe']['score']:.2f} at {_fmt_x(r['safe']['at'])}"
            for r in rows
        )
        lines.append(
            f"| {names.get(m, m)} | {seeds} | {' / '.join(f'{v:.2f}' for v in scores)} "
            f"({float(np.mean(scores)):.2f}) | {' / '.join(_fmt_x(r['at']) for r in rows)} | "
            f"{danger} | {safe} | {' / '.join(_fmt_x(r['end']) for r in rows)} |"
        )
    return lines


def format_cell(cell: tuple[float, float, int] | None, key: str) -> str:
    if cell is None:
        return "∞ (no obstacle)" if key == "min_obstacle_distance" else "—"
    unit = LABELS.get(key, (key, ""))[1]
    return f"{cell[0]:.2f} ± {cell[1]:.2f} {unit}".rstrip()


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def column_names(methods, budgets: dict) -> dict[str, str]:
    """Column names: a † marks a method that queried the expert online."""
    return {m: f"{m} †" if budgets.get(m, {}).get("online") else m for m in methods}


def table_md(cells: dict, names: dict) -> list[str]:
    methods = list(cells)
    lines = [
        "| indicator | " + " | ".join(names[m] for m in methods) + " |",
        "| --- |" + " --- |" * len(methods),
    ]
    for key in TABLE_ROWS:
        lines.append(
            f"| {ROW_LABELS.get(key, key)} | "
            + " | ".join(format_cell(cells[m][key], key) for m in methods)
            + " |"
        )
    return lines


def interval_md(cells: dict, names: dict) -> list[str]:
    methods = list(cells)
    lines = [
        "| indicator | " + " | ".join(names[m] for m in methods) + " |",
        "| --- |" + " --- |" * len(methods),
    ]
    for key in INTERVAL_ROWS:
        unit = LABELS.get(key, (key, ""))[1]
        row = []
        for m in methods:
            c = cells[m].get(key)
            row.append(
                "∞ (no obstacle)"
                if c is None and key == "min_obstacle_distance"
                else "—"
                if c is None
                else f"{c[0]:.2f} [{c[1]:.2f}, {c[2]:.2f}] {unit}".rstrip()
            )
        lines.append(f"| {ROW_LABELS.get(key, key)} | " + " | ".join(row) + " |")
    return lines


def improvement_md(cells: dict, reference: str, names: dict) -> list[str]:
    keys = list(HIGHER_IS_BETTER)
    lines = [
        "| against | "
        + " | ".join(
            f"{ROW_LABELS.get(k, k)} ({'higher' if HIGHER_IS_BETTER[k] else 'lower'})" for k in keys
        )
        + " |",
        "| --- |" + " --- |" * len(keys),
    ]
    for m, row in cells.items():
        vals = [
            "—" if row[k] is None else f"{row[k][0]:.2f} [{row[k][1]:.2f}, {row[k][2]:.2f}]"
            for k in keys
        ]
        lines.append(f"| {names[m]} | " + " | ".join(vals) + " |")
    return lines


def _fmt_count(key: str, v: float) -> str:
    if key == "wall_s":
        return (
            "—"
            if not v
            else f"{int(v // 3600)} h {int(v % 3600 // 60):02d} min"
            if v >= 3600
            else f"{v / 60:.1f} min"
        )
    return f"{v:,.0f}"


def budget_md(budgets: dict, names: dict) -> list[str]:
    lines = [
        "| method | " + " | ".join(lbl for _, lbl in _BUDGET_COLUMNS) + " |",
        "| --- |" + " --- |" * len(_BUDGET_COLUMNS),
    ]
    for m, b in budgets.items():
        if b["reference"]:
            lines.append(f"| {names[m]} | " + " | ".join(["—"] * len(_BUDGET_COLUMNS)) + " |")
            continue
        lines.append(
            f"| {names[m]} | " + " | ".join(_fmt_count(k, b[k]) for k, _ in _BUDGET_COLUMNS) + " |"
        )
    return lines


def runs_md(evals: list[dict], root: Path) -> list[str]:
    lines = [
        "| method | seeds | episodes per evaluation | reward | evaluations |",
        "| --- | --- | --- | --- | --- |",
    ]
    for method, evs in by_method(evals).items():
        seeds = sorted({e.get("seed") for e in evs}, key=lambda s: (s is None, s or 0))
        eps = sorted({e.get("n_episodes", len(e.get("rows", []))) for e in evs})
        rewards = sorted({str(e.get("reward", "?")) for e in evs})
        files = ", ".join(f"`{relative(e['_path'], root)}`" for e in evs)
        lines.append(
            f"| {method} | {', '.join('—' if s is None else str(s) for s in seeds)} | "
            f"{', '.join(map(str, eps))} | {', '.join(rewards)} | {files} |"
        )
    return lines


def relative(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def suite_line(evs: list[dict]) -> str:
    s = evs[0]["suite"]
    pert = ", ".join(f"{k} {v:g}" for k, v in (s.get("perturbation") or {}).items())
    return (
        f"Suite `{s.get('name')}` ({s.get('purpose')}): {s.get('episodes')} episodes per "
        f"evaluation, seed {s.get('seed')}; per episode: {pert or 'no perturbation'}."
    )


def validation_suite_names(evs: list[dict]) -> str:
    names = sorted(
        {
            str((e.get("selection") or {}).get("suite", {}).get("name"))
            for e in evs
            if (e.get("selection") or {}).get("suite")
        }
    )
    return ", ".join(names) or "validation"
