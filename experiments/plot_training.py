"""Training curves of a sweep (the paper's Fig. 3-6): mean ± std across seeds per method.

    python experiments/plot_training.py <multirun dir> [<dir> ...] [--out fig3.png]
        [--x episodes|updates|frames] [--metric normalised_return] [--source evaluations|episodes]
        [--per-agent | --no-per-agent] [--discriminator]

Every job directory below the given directories (one holding ``.hydra/config.yaml`` and
``metrics.json``, or a ``stage=pipeline`` job's ``pipeline.json``) is read:

* stage 1 (madac, maidac, gail, masac): ``history.evaluations`` rows (deterministic evaluations;
  ``--source episodes``: the training episodes' rows) against ``episodes``; one panel per scenario;
* stage 2 (maigdt, cql): the evaluation rows of every task against ``updates``, one panel per task
  and AUV (``<metric>_agent<i>``, Fig. 5) unless ``--no-per-agent``, with the dataset's own score
  as a dashed line;
* ``stage=pipeline`` (FISHER): its MADAC step as stage 1, its MAIGDT step as stage 2;
* a stage-1 job that has not written ``metrics.json`` yet (running, or stopped before its end):
  its CSV logger's evaluation rows (``<stage>/scalars/eval/*.csv``), so a sweep can be watched
  and an interrupted run still shows its curves.

``--discriminator`` draws the discriminator's diagnostics of the stage-1 jobs instead (MADAC and
MAIDAC log them at every evaluation, ``disc_*``): its mean logit on expert, policy and absorbing
rows, its accuracy, and the share of absorbing rows in the buffer and in its batches; one panel
each, one band per method.

Jobs are labelled by their method (stage, discriminator, reward for MASAC: the report's column
names; a ``method=<file>`` override is added in brackets, e.g. ``madac (stage1_bc)``) plus the
settings that differ between the jobs read (n_experts, tasks, swept overrides
other than the seed); the seeds of a label are one band: the runs are interpolated onto the first
run's x points inside the range all runs cover, then mean ± population std (as
``fisher_rl.eval.plots.plot_curves``). Prints the final value of each method (mean ± std over its
runs), per job what its validation evaluations offer the ``best`` and ``safe`` selection rules,
and the wall-clock of each job (``wall_s`` in ``metrics.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from fisher_rl.eval.report_tables import best_danger_free, selection_x  # noqa: E402

STAGE1 = ("madac", "gail", "masac")
STAGE2 = ("maigdt", "cql")
DEFAULT_X = {1: "episodes", 2: "updates"}
#: overrides that never distinguish methods in a label (the seed is the band; the rest is
#: already in the method name, a panel, or the output location).
_NOT_LABEL = ("seed", "method", "stage", "discriminator", "scenario", "resume", "paths.data")


# --------------------------------------------------------------------------- reading
@dataclass
class Job:
    """One Hydra job of a sweep and the training metrics it wrote."""

    path: Path
    config: dict
    overrides: list[str]
    metrics: dict[int, dict] = field(default_factory=dict)  # {training stage (1 | 2): metrics.json}
    method: str = ""
    label: str = ""

    @property
    def seed(self):
        return self.config.get("seed")

    @property
    def wall_s(self) -> float | None:
        vals = [m.get("wall_s") for m in self.metrics.values()]
        vals = [float(v) for v in vals if isinstance(v, (int, float))]
        return sum(vals) if vals else None


def stage_settings(config: dict) -> tuple[str, dict]:
    """(stage name, its settings) of a job config: ``stage`` names it and the settings sit under
    that name; a job config whose ``stage`` holds the settings (with their ``name``) reads too."""
    stage = config.get("stage")
    if isinstance(stage, dict):
        return str(stage.get("name")), stage
    return str(stage), config.get(str(stage)) or {}


def method_name(config: dict) -> str:
    """The report's column name of a job (``fisher_rl.stages.evaluate.method_name``
    from a config)."""
    name, stage = stage_settings(config)
    if name == "madac":
        disc = config.get("discriminator") or (stage.get("algo") or {}).get("discriminator")
        return "maidac" if disc == "decentralized" else "madac"
    if name == "masac":
        return f"masac_{config.get('reward')}"
    if name == "pipeline":
        return "fisher"
    return name


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _pipeline_metrics(job_dir: Path) -> dict[int, dict]:
    """A pipeline job's MADAC (stage 1) and MAIGDT (stage 2) step metrics."""
    info = _read_json(job_dir / "pipeline.json") or {}
    out = {}
    for stage, step in ((1, "madac"), (2, "maigdt")):
        ck = (info.get("steps") or {}).get(step)
        m = _read_json(Path(ck).parent / "metrics.json") if ck else None
        if m is not None:
            out[stage] = m
    return out


def load_job(job_dir: Path) -> Job | None:
    """The job in ``job_dir`` (None when it holds no training metrics)."""
    job_dir = Path(job_dir)
    cfg_file = job_dir / ".hydra" / "config.yaml"
    if not cfg_file.is_file():
        return None
    config = yaml.safe_load(cfg_file.read_text()) or {}
    ov_file = job_dir / ".hydra" / "overrides.yaml"
    overrides = (
        [str(o) for o in (yaml.safe_load(ov_file.read_text()) or [])] if ov_file.is_file() else []
    )
    name, _ = stage_settings(config)
    if name == "pipeline":
        metrics = _pipeline_metrics(job_dir)
    else:
        m = _read_json(job_dir / "metrics.json")
        if m is None and name in STAGE1:
            m = _csv_metrics(job_dir / name / "scalars" / "eval")
        metrics = {} if m is None else {2 if name in STAGE2 else 1: m}
    if not metrics:
        return None
    method = method_name(config)
    chosen = next((o.partition("=")[2] for o in overrides if o.startswith("method=")), None)
    if chosen and chosen != method:
        method = f"{method} ({chosen})"
    return Job(job_dir, config, overrides, metrics, method=method)


def _csv_metrics(eval_dir: Path) -> dict | None:
    """Evaluation rows of a stage-1 job from its CSV logger (one ``<key>.csv`` of ``step,value``
    lines per key, the step being env frames), as ``{"history": {"evaluations": rows}}``; None
    when there are none."""
    if not eval_dir.is_dir():
        return None
    rows: dict[int, dict] = defaultdict(dict)
    for f in sorted(eval_dir.glob("*.csv")):
        for line in f.read_text().splitlines():
            step, _, value = line.partition(",")
            try:
                rows[int(float(step))][f.stem] = float(value)
            except ValueError:
                continue
    if not rows:
        return None
    return {
        "history": {"evaluations": [{"frames": k, **v} for k, v in sorted(rows.items())]},
        "partial": True,
    }


def find_jobs(paths) -> list[Job]:
    """Every job with training metrics below ``paths`` (job directories or sweep directories)."""
    jobs, seen = [], set()
    for p in map(Path, paths):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such directory")
        for cfg in sorted([p / ".hydra" / "config.yaml", *p.rglob(".hydra/config.yaml")]):
            d = cfg.parent.parent.resolve()
            if d in seen or not cfg.is_file():
                continue
            seen.add(d)
            job = load_job(d)
            if job is not None:
                jobs.append(job)
    return jobs


def _label_candidates(job: Job) -> dict[str, str]:
    """The settings that may tell a job's method apart: n_experts, N, tasks, the reward setting
    (in MASAC's name already) and root-level overrides (not budgets: ``<stage>.*`` overrides)."""
    cfg = job.config
    _, stage = stage_settings(cfg)
    tasks = stage.get("tasks")
    cand = {
        "n_experts": str(cfg.get("n_experts")),
        "n_agents": str(cfg.get("n_agents")),
        "tasks": "+".join(map(str, tasks)) if tasks else "-",
    }
    if not job.method.startswith("masac"):
        cand["reward"] = str(cfg.get("reward"))
    sn = (stage.get("algo") or {}).get("use_spectral_norm")
    if sn is not None and job.method in ("madac", "maidac"):
        cand["spectral_norm"] = str(bool(sn)).lower()
    for o in job.overrides:
        key, _, val = o.lstrip("+~").partition("=")
        if "." not in key and "/" not in key and key not in _NOT_LABEL:
            cand[key] = val
    return cand


def label_jobs(jobs: list[Job]) -> None:
    """``job.label``: its method plus every setting whose value differs between the ``jobs`` that
    have it (e.g. ``madac n_experts=5`` in Fig. 4)."""
    cands = [_label_candidates(j) for j in jobs]
    keys = sorted({k for c in cands for k in c})
    varying = [k for k in keys if len({c[k] for c in cands if k in c}) > 1]
    for job, c in zip(jobs, cands, strict=True):
        job.label = " ".join([job.method, *(f"{k}={c[k]}" for k in varying if k in c)])


# --------------------------------------------------------------------------- curves
def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


#: x keys of rows that name it in the singular (the training-episode rows: ``episode``).
_X_ALIAS = {"episodes": "episode", "updates": "update"}


def _series(rows, x: str, key: str):
    xs = [x, _X_ALIAS.get(x, x)]
    pts = [
        (next(r[k] for k in xs if _num(r.get(k))), r[key])
        for r in rows
        if any(_num(r.get(k)) for k in xs) and _num(r.get(key))
    ]
    if not pts:
        return None
    a = np.asarray(sorted(pts, key=lambda p: p[0]), dtype=float)
    return a[:, 0], a[:, 1]


def job_curves(
    job: Job, stage: int, x: str, metric: str, per_agent: bool, source: str = "evaluations"
):
    """``(curves, dataset)``: ``{(task, agent): (x, y)}`` and ``{(task, agent): (dataset value,
    exact)}`` of one job's training stage ``stage``; ``agent`` is None for the mean over AUVs;
    ``exact`` is False where the AUV's dataset score stands in for the mean over AUVs."""
    m = job.metrics.get(stage)
    if m is None:
        return {}, {}
    hist = m.get("history") or {}
    n = int(job.config.get("n_agents", 2))
    agents = list(range(n)) if per_agent else [None]

    def key(a):
        return metric if a is None else f"{metric}_agent{a}"

    curves, dataset = {}, {}
    if stage == 1:
        rows = hist.get(source) or (hist.get("episodes") if source == "evaluations" else None) or []
        task = str(job.config.get("scenario"))
        for a in agents:
            s = _series(rows, x, key(a))
            if s is not None:
                curves[(task, a)] = s
        return curves, dataset
    by_task: dict[str, list[dict]] = defaultdict(list)
    for r in hist.get("evaluations") or []:
        if "task" in r:  # CQL: one flat row per task and evaluation
            by_task[str(r["task"])].append(r)
        else:  # MAIGDT: {"updates": u, <task>: {...}, ...}
            for t, ev in r.items():
                if isinstance(ev, dict):
                    by_task[str(t)].append({x: r.get(x), **ev})
    scores = m.get("dataset") or {}
    for t, rows in by_task.items():
        for a in agents:
            s = _series(rows, x, key(a))
            if s is not None:
                curves[(t, a)] = s
            d = (scores.get(t) or {}).get(key(a))
            if not _num(d):
                d = next(
                    (r[f"dataset_{key(a)}"] for r in rows if _num(r.get(f"dataset_{key(a)}"))), None
                )
            if _num(d):
                dataset[(t, a)] = (float(d), True)
            elif a is not None and _num((scores.get(t) or {}).get(metric)):
                # CQL logs the dataset's mean over AUVs only: a stand-in where no job has the AUV's
                dataset[(t, a)] = (float(scores[t][metric]), False)
    return curves, dataset


def band(runs: list[tuple[np.ndarray, np.ndarray]]):
    """``(grid, mean, std)`` of several runs: interpolated onto the first run's x values inside
    the range every run covers; population std (one run: 0). None when the ranges do not overlap."""
    lo = max(float(np.min(x)) for x, _ in runs)
    hi = min(float(np.max(x)) for x, _ in runs)
    grid = np.asarray(runs[0][0], dtype=float)
    grid = grid[(grid >= lo) & (grid <= hi)]
    if grid.size == 0:
        return None
    ys = np.stack(
        [np.interp(grid, np.asarray(x, dtype=float), np.asarray(y, dtype=float)) for x, y in runs]
    )
    return grid, ys.mean(0), ys.std(0)


def final_values(runs) -> tuple[float, float, int]:
    """Mean ± population std of the runs' last values, and the number of runs."""
    last = np.asarray([float(y[-1]) for _, y in runs], dtype=float)
    return float(last.mean()), float(last.std()), len(last)


def collect(
    jobs: list[Job], stage: int, x: str, metric: str, per_agent: bool, source: str = "evaluations"
):
    """``(series, dataset)``: ``{panel: {label: [(x, y) per job]}}`` and
    ``{panel: dataset mean}``."""
    series: dict = defaultdict(lambda: defaultdict(list))
    dsets: dict = defaultdict(list)
    for job in jobs:
        curves, dataset = job_curves(job, stage, x, metric, per_agent, source)
        for panel, xy in curves.items():
            series[panel][job.label].append(xy)
        for panel, v in dataset.items():
            dsets[panel].append(v)
    means = {}
    for panel, vals in dsets.items():  # the AUV's own dataset score where any job logged it
        exact = [v for v, ok in vals if ok]
        means[panel] = float(np.mean(exact or [v for v, _ in vals]))
    return {p: dict(v) for p, v in series.items()}, means


# --------------------------------------------------------------------------- figure and tables
def _panel_title(panel, stage: int) -> str:
    task, agent = panel
    what = f"scenario {task}" if stage == 1 else f"task {task}"
    return what if agent is None else f"{what}, AUV {agent + 1}"


def plot(
    series, dataset, path: Path, stage: int, x: str, metric: str, title: str | None = None
) -> Path:
    from fisher_rl.envs.render import AUV_COLORS
    from fisher_rl.utils.io import atomic_path

    panels = sorted(series, key=lambda p: (str(p[0]), -1 if p[1] is None else p[1]))
    tasks = list(dict.fromkeys(str(p[0]) for p in panels))
    ncols = max(sum(1 for p in panels if str(p[0]) == t) for t in tasks)
    fig, axes = plt.subplots(
        len(tasks), ncols, figsize=(5.2 * ncols, 3.8 * len(tasks)), dpi=100, squeeze=False
    )
    labels = list(dict.fromkeys(lab for p in panels for lab in series[p]))
    colours = {lab: AUV_COLORS[i % len(AUV_COLORS)] for i, lab in enumerate(labels)}
    col_of = defaultdict(int)
    for ax in axes.flat:
        ax.set_visible(False)
    for panel in panels:
        r = tasks.index(str(panel[0]))
        ax = axes[r][col_of[r]]
        col_of[r] += 1
        ax.set_visible(True)
        for lab, runs in series[panel].items():
            b = band(runs)
            if b is None:
                continue
            grid, mean, std = b
            ax.plot(
                grid,
                mean,
                color=colours[lab],
                lw=1.6,
                marker="o" if grid.size < 30 else None,
                ms=3,
                label=f"{lab} ({len(runs)} run{'s' * (len(runs) > 1)})",
            )
            ax.fill_between(grid, mean - std, mean + std, color=colours[lab], alpha=0.2, lw=0)
        if panel in dataset:
            ax.axhline(dataset[panel], color="k", ls="--", lw=1.2, label="dataset mean")
        ax.set_title(_panel_title(panel, stage), fontsize=10)
        ax.set_xlabel(x)
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    if title:
        fig.suptitle(title)
    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)


#: the discriminator diagnostics of a MADAC/MAIDAC evaluation row, and their panel titles.
DISCRIMINATOR_KEYS = {
    "disc_expert_logit": "D logit, expert rows",
    "disc_policy_logit": "D logit, policy rows",
    "disc_absorbing_logit": "D logit, absorbing row",
    "disc_accuracy": "D accuracy",
    "disc_buffer_absorbing_share": "absorbing share of the buffer",
    "disc_batch_absorbing_share": "absorbing share of D's batches",
}


def plot_discriminator(jobs: list[Job], x: str, path: Path, title: str | None = None):
    """One panel per discriminator diagnostic (``DISCRIMINATOR_KEYS``), one band per method;
    returns ``(path, {key: series})``, or ``(None, {})`` when no job logged any."""
    from fisher_rl.envs.render import AUV_COLORS
    from fisher_rl.utils.io import atomic_path

    found = {}
    for key in DISCRIMINATOR_KEYS:
        series, _ = collect(jobs, 1, x, key, per_agent=False)
        merged = defaultdict(list)
        for by_label in series.values():  # every scenario into one panel per key
            for lab, runs in by_label.items():
                merged[lab].extend(runs)
        if merged:
            found[key] = dict(merged)
    if not found:
        return None, {}
    labels = list(dict.fromkeys(lab for s in found.values() for lab in s))
    colours = {lab: AUV_COLORS[i % len(AUV_COLORS)] for i, lab in enumerate(labels)}
    ncols = 3
    nrows = math.ceil(len(found) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.2 * ncols, 3.8 * nrows), dpi=100, squeeze=False
    )
    for ax in axes.flat[len(found) :]:
        ax.set_visible(False)
    for ax, (key, by_label) in zip(axes.flat, found.items(), strict=False):
        for lab, runs in by_label.items():
            b = band(runs)
            if b is None:
                continue
            grid, mean, std = b
            ax.plot(grid, mean, color=colours[lab], lw=1.6, label=f"{lab} ({len(runs)})")
            ax.fill_between(grid, mean - std, mean + std, color=colours[lab], alpha=0.2, lw=0)
        ax.set_title(DISCRIMINATOR_KEYS[key], fontsize=10)
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(title or "Stage-1 discriminator: mean ± std across seeds")
    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path), found


def discriminator_table(found: dict) -> list[str]:
    """Per method, the last value of each diagnostic (mean over its runs) and, in the last column,
    how many runs end with the absorbing logit above their policy rows' mean logit."""
    labels = list(dict.fromkeys(lab for s in found.values() for lab in s))
    keys = list(found)
    lines = [
        f"{'method':<32} "
        + " ".join(f"{k.removeprefix('disc_')[:22]:>22}" for k in keys)
        + "  absorbing > policy"
    ]
    for lab in labels:
        cells = []
        for k in keys:
            runs = found[k].get(lab)
            cells.append(f"{final_values(runs)[0]:>22.4f}" if runs else f"{'-':>22}")
        above = "-"
        absorbing, policy = (
            found.get("disc_absorbing_logit", {}).get(lab),
            found.get("disc_policy_logit", {}).get(lab),
        )
        if absorbing and policy and len(absorbing) == len(policy):
            n_above = sum(
                float(a[1][-1]) > float(p[1][-1]) for a, p in zip(absorbing, policy, strict=True)
            )
            above = f"{n_above}/{len(policy)}"
        lines.append(f"{lab[:32]:<32} " + " ".join(cells) + f"  {above}")
    return lines


def final_table(series, dataset, stage: int) -> list[str]:
    lines = [
        f"{'method':<32} {'panel':<22} {'runs':>4} {'final x':>8}  "
        f"{'final (mean ± std)':<20} dataset"
    ]
    for panel in sorted(series, key=lambda p: (str(p[0]), -1 if p[1] is None else p[1])):
        for lab, runs in series[panel].items():
            m, s, n = final_values(runs)
            xs = sorted({int(x[-1]) for x, _ in runs})
            ds = f"{dataset[panel]:.3f}" if panel in dataset else "-"
            lines.append(
                f"{lab:<32} {_panel_title(panel, stage):<22} {n:>4} {'/'.join(map(str, xs)):>8}  "
                f"{f'{m:.3f} ± {s:.3f}':<20} {ds}"
            )
    return lines


def _at(row: dict) -> str:
    """Where an evaluation lay: its env frames, or its updates for a job without env frames."""
    x = selection_x(row)
    if x is None:
        return "-"
    return f"{x[1] / 1000:.1f}k fr" if x[0] == "frames" else f"{int(x[1])} upd"


def selection_table(jobs: list[Job], stage: int) -> list[str]:
    """Per job, what its validation evaluations offer each selection rule: the best score and
    where it lay with its danger time (``best``), the best among those with zero danger time
    (``safe``), the last evaluation, and how the run ended (``partial``: no ``metrics.json``)."""
    head = (
        f"{'method':<32} {'seed':>4} {'evals':>5} {'best (danger s) at':>26} "
        f"{'best danger-free at':>22} {'last at':>20} ended"
    )
    lines = [head]
    for j in jobs:
        m = j.metrics.get(stage) or {}
        rows = [
            r for r in (m.get("history") or {}).get("evaluations") or [] if _num(r.get("score"))
        ]
        if not rows:
            continue
        best = max(rows, key=lambda r: r["score"])
        safe = best_danger_free(rows)
        danger = best.get("danger_time")
        d = f"{danger:.1f}" if _num(danger) else "-"
        kept = f"{best['score']:.3f} ({d}) {_at(best)}"
        kept_safe = f"{safe['score']:.3f} {_at(safe)}" if safe else "-"
        last = f"{rows[-1]['score']:.3f} {_at(rows[-1])}"
        ended = "partial" if m.get("partial") else m.get("stopped_by", "-")
        lines.append(
            f"{j.label[:32]:<32} {str(j.seed):>4} {len(rows):>5} {kept:>26} {kept_safe:>22} "
            f"{last:>20} {ended}"
        )
    return lines


def _duration(s: float | None) -> str:
    if s is None:
        return "-"
    return f"{s:.0f} s" if s < 60 else f"{s / 60:.1f} min" if s < 3600 else f"{s / 3600:.2f} h"


def wall_table(jobs: list[Job]) -> list[str]:
    """The wall-clock of each job's training (``wall_s``; a pipeline job: its
    MADAC + MAIGDT steps)."""
    lines = [f"{'job':<56} {'method':<24} {'seed':>4} {'wall-clock':>10}"]
    for j in jobs:
        lines.append(
            f"{j.path.name[:56]:<56} {j.label[:24]:<24} {str(j.seed):>4} {_duration(j.wall_s):>10}"
        )
    walls = [j.wall_s for j in jobs if j.wall_s is not None]
    lines.append(
        f"{'total (one job at a time)':<56} {'':<24} {'':>4} "
        f"{_duration(sum(walls) if walls else None):>10}"
    )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", help="multirun (sweep) directories or job directories")
    ap.add_argument("--out", help="PNG to write (default: <first dir>/training_<x>.png)")
    ap.add_argument(
        "--x",
        choices=("episodes", "updates", "frames"),
        help="x axis (default: episodes for stage-1 jobs, updates for stage-2 jobs)",
    )
    ap.add_argument("--metric", default="normalised_return")
    ap.add_argument(
        "--source",
        choices=("evaluations", "episodes"),
        default="evaluations",
        help="stage 1: deterministic evaluations (default) or training episodes",
    )
    ap.add_argument(
        "--stage",
        type=int,
        choices=(1, 2),
        help="which training stage to plot (default: from the jobs; pipeline jobs have both)",
    )
    ap.add_argument(
        "--per-agent",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="one panel per AUV (default: yes for stage 2, no for stage 1)",
    )
    ap.add_argument(
        "--discriminator",
        action="store_true",
        help="stage 1: the discriminator's diagnostics (disc_*) instead of --metric",
    )
    ap.add_argument("--title")
    args = ap.parse_args(argv)

    jobs = find_jobs(args.dirs)
    if not jobs:
        print(f"no job with metrics.json under {', '.join(args.dirs)}", file=sys.stderr)
        return 2
    label_jobs(jobs)
    stage = args.stage
    if stage is None:
        stages = {s for j in jobs for s in j.metrics}
        if args.x in ("updates",) and 2 in stages:
            stage = 2
        elif len(stages) > 1:
            print(
                "jobs of both training stages (or pipeline jobs): choose one with --stage 1|2",
                file=sys.stderr,
            )
            return 2
        else:
            stage = stages.pop()
    x = args.x or DEFAULT_X[stage]
    if args.discriminator:
        if stage != 1:
            print(
                "--discriminator: only stage-1 (MADAC/MAIDAC) jobs log the discriminator",
                file=sys.stderr,
            )
            return 2
        out = Path(args.out) if args.out else Path(args.dirs[0]) / f"discriminator_{x}.png"
        path, found = plot_discriminator(jobs, x, out, title=args.title)
        if path is None:
            print(f"no disc_* rows against {x} in {len(jobs)} job(s)", file=sys.stderr)
            return 2
        print("\n".join(discriminator_table(found)))
        print(f"\nfigure: {path}")
        return 0
    per_agent = (stage == 2) if args.per_agent is None else args.per_agent
    series, dataset = collect(jobs, stage, x, args.metric, per_agent, args.source)
    if not series:
        print(
            f"no {args.metric} rows against {x} in the stage-{stage} metrics of {len(jobs)} job(s)",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out) if args.out else Path(args.dirs[0]) / f"training_{x}.png"
    what = "Stage 1 (online training)" if stage == 1 else "Stage 2 (offline)"
    plot(
        series,
        dataset,
        out,
        stage,
        x,
        args.metric,
        title=args.title or f"{what}: mean ± std across seeds",
    )
    print("\n".join(final_table(series, dataset, stage)))
    print()
    print("\n".join(selection_table(jobs, stage)))
    print()
    print("\n".join(wall_table(jobs)))
    print(f"\nfigure: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
