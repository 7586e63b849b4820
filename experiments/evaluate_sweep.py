"""Evaluate every trained job of a sweep: ``stage=evaluate`` on each job's kept policy.

    python experiments/evaluate_sweep.py <multirun dir> [--suite test] [--episodes N]
        [--registry DIR] [--safe] [--label NAME] [--force] [--dry-run] [--report]
        [-- <extra overrides>]

For every job directory below the sweep directory (one holding ``.hydra/config.yaml`` and a
``checkpoint.pt``), runs, one after the other,

    python -m fisher_rl stage=evaluate evaluate.policy=<job>/policy.pt evaluate.suite=<suite>
        scenario=.. n_agents=.. seed=.. reward=.. paths.data=..
        [the job's env.* / dynamics overrides] [evaluate.registry=<DIR>]
        hydra.run.dir=<job>/evaluation

(``policy.pt``: the policy the run kept, best on validation by default; ``checkpoint.pt`` for a
job made before runs kept one; with ``--safe`` also ``safe_policy.pt``, the safe selection rule's,
into ``<job>/evaluation_safe``, reported as ``<method>_safe``; ``--label NAME``: the method's name
in the report instead of the checkpoint's, ``NAME_safe`` for the safe rule's policy, for a recipe
of ours trained by a stage of the paper's),

with the job's settings read from its ``.hydra/config.yaml`` and from the directory the sweep was
launched from (``hydra.runtime.cwd``, so that a relative ``paths.data`` means the same). Jobs
that already hold ``evaluation/evaluation.json`` are skipped unless ``--force``; ``stage=pipeline``
jobs (no top-level checkpoint) evaluate themselves. Then (or with ``--report``, at once)

    python -m fisher_rl stage=report path=<multirun dir>

builds Table 2 from every ``evaluation.json`` below it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import yaml

#: where each rule's evaluation goes in a job directory
EVALUATION_DIRS = {"best": "evaluation", "safe": "evaluation_safe"}
#: root overrides of a training job that the evaluation must repeat (the env it was trained in).
_ENV_PREFIXES = ("env.", "dynamics")


def quote(value) -> str:
    """A Hydra override value that may hold ``,``, ``=``, spaces or quotes
    (job directory names do)."""
    s = str(value).replace("\\", "\\\\").replace("'", "\\'")
    return f"'{s}'"


def find_jobs(sweep: Path) -> list[Path]:
    """Job directories below ``sweep`` with a top-level ``checkpoint.pt`` and a Hydra config."""
    jobs = []
    for cfg in sorted(Path(sweep).rglob(".hydra/config.yaml")):
        job = cfg.parent.parent
        if (job / "checkpoint.pt").is_file():
            jobs.append(job)
    return jobs


def evaluate_command(
    job: Path,
    episodes: int | None = None,
    extra: list[str] = (),
    suite: str = "test",
    registry: Path | None = None,
    rule: str = "best",
    label: str | None = None,
) -> tuple[list[str], Path]:
    """``(argv, cwd)`` of the ``stage=evaluate`` run of one job's policy kept by ``rule`` (``best``:
    ``policy.pt``, the run's own choice; ``safe``: ``safe_policy.pt``), published as ``label``
    (``label_safe`` for the safe rule) where given."""
    cfg = yaml.safe_load((job / ".hydra" / "config.yaml").read_text()) or {}
    hydra_file = job / ".hydra" / "hydra.yaml"
    cwd = Path.cwd()
    if hydra_file.is_file():
        h = (yaml.safe_load(hydra_file.read_text()) or {}).get("hydra") or {}
        cwd = Path((h.get("runtime") or {}).get("cwd") or cwd)
    ov_file = job / ".hydra" / "overrides.yaml"
    overrides = (
        [str(o) for o in (yaml.safe_load(ov_file.read_text()) or [])] if ov_file.is_file() else []
    )
    env_overrides = [o for o in overrides if o.lstrip("+~").startswith(_ENV_PREFIXES)]
    if rule == "safe":
        policy = job / "safe_policy.pt"
    else:
        policy = job / "policy.pt" if (job / "policy.pt").is_file() else job / "checkpoint.pt"
    argv = [
        sys.executable,
        "-m",
        "fisher_rl",
        "stage=evaluate",
        f"evaluate.policy={quote(policy.resolve())}",
        f"evaluate.suite={suite}",
        f"scenario={quote(cfg.get('scenario', '1'))}",
        f"n_agents={int(cfg.get('n_agents', 2))}",
        f"seed={int(cfg.get('seed', 0))}",
        f"reward={cfg.get('reward', 'mixed')}",
        f"paths.data={quote((cfg.get('paths') or {}).get('data', './data'))}",
        *env_overrides,
        *([f"evaluate.episodes={episodes}"] if episodes else []),
        *([f"evaluate.registry={quote(Path(registry).resolve())}"] if registry else []),
        f"hydra.run.dir={quote((job / EVALUATION_DIRS[rule]).resolve())}",
        *(
            [f"evaluate.label={label}_safe" if rule == "safe" else f"evaluate.label={label}"]
            if label
            else []
        ),
        *extra,
    ]
    return argv, cwd


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", type=Path, help="a multirun directory (or a parent of several)")
    ap.add_argument(
        "--suite",
        default="test",
        help="the evaluation suite (src/fisher_rl/conf/suites; default test)",
    )
    ap.add_argument(
        "--episodes", type=int, default=None, help="episodes per policy (default: the suite's)"
    )
    ap.add_argument(
        "--registry", type=Path, default=None, help="also publish into this results registry"
    )
    ap.add_argument(
        "--safe",
        action="store_true",
        help="also evaluate each job's safe_policy.pt (the safe rule)",
    )
    ap.add_argument(
        "--label",
        default=None,
        help="the method's name in the report (default: the checkpoint's; NAME_safe for --safe)",
    )
    ap.add_argument(
        "--force", action="store_true", help="re-evaluate jobs that already have evaluation.json"
    )
    ap.add_argument("--dry-run", action="store_true", help="print the commands only")
    ap.add_argument("--report", action="store_true", help="then run stage=report path=<sweep>")
    args = ap.parse_args(argv)
    if not args.sweep.is_dir():
        print(f"{args.sweep}: no such directory", file=sys.stderr)
        return 2
    jobs = find_jobs(args.sweep)
    if not jobs:
        print(
            f"{args.sweep}: no job with a checkpoint.pt (stage=pipeline jobs evaluate themselves)"
        )
    failed = []
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    rules = ("best", "safe") if args.safe else ("best",)
    for k, job in enumerate(jobs, 1):
        for rule in rules:
            name = job.name if rule == "best" else f"{job.name} (safe rule)"
            if (job / EVALUATION_DIRS[rule] / "evaluation.json").is_file() and not args.force:
                print(f"[{k}/{len(jobs)}] {name}: already evaluated (--force re-evaluates)")
                continue
            if rule == "safe" and not (job / "safe_policy.pt").is_file():
                print(
                    f"[{k}/{len(jobs)}] {name}: no safe_policy.pt (a run from before the safe rule)"
                )
                continue
            cmd, cwd = evaluate_command(
                job, args.episodes, extra, args.suite, args.registry, rule, args.label
            )
            print(
                f"[{k}/{len(jobs)}] {name}\n  (cd {cwd} && python {' '.join(cmd[1:])})", flush=True
            )
            if args.dry_run:
                continue
            if subprocess.run(cmd, cwd=cwd, env=env).returncode != 0:
                failed.append(job)
    if failed:
        print(
            f"{len(failed)} evaluation(s) failed: " + ", ".join(j.name for j in failed),
            file=sys.stderr,
        )
    if args.report and not args.dry_run:
        cmd = [
            sys.executable,
            "-m",
            "fisher_rl",
            "stage=report",
            f"path={quote(args.sweep.resolve())}",
            f"hydra.run.dir={quote((args.sweep / 'report' / '.hydra_run').resolve())}",
        ]
        print(f"report: python {' '.join(cmd[1:])}", flush=True)
        if subprocess.run(cmd, env=env).returncode != 0:
            return 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
