"""Time to quality: the wall-clock a training run needs to first reach a validation score.

    python benchmarks/time_to_quality.py <run dir> [<run dir> ...] [--threshold 0.9] [--scenario 1]
        [--episodes 20] [--legacy] [--json out.json]

A run directory holds the policy snapshots a training run wrote (``snapshots/episode<k>.pt``,
every ``checkpoint_interval`` episodes). Each snapshot is evaluated on the scenario's
``validation`` suite, and the run's time to quality is the time from the run's start (its
``.hydra/config.yaml``) to the write time of the first snapshot whose mean expert-normalised
return reaches ``--threshold``. Snapshot times include everything the run did until then
(collection, updates, checkpoints), but no evaluation: runs that evaluate during training are
timed the same way as runs that do not. ``--legacy`` reads snapshots written before files held
only tensors and plain data (``torch.load(weights_only=False)``: only for files you made).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import torch

from fisher_rl.algos.registry import load_policy
from fisher_rl.data import dataset_info
from fisher_rl.eval.evaluate import evaluate_policy
from fisher_rl.eval.suites import load_suite
from fisher_rl.experts.normalisation import ReturnNormaliser
from fisher_rl.utils.torch_files import save_state


def _start_time(run: Path) -> float:
    for f in (run / ".hydra" / "config.yaml", run / "__main__.log"):
        if f.is_file():
            return f.stat().st_mtime
    raise SystemExit(f"{run}: no .hydra/config.yaml to time the run's start by")


def _readable(snap: Path, legacy: bool, tmp: Path) -> Path:
    if not legacy:
        return snap
    state = torch.load(snap, map_location="cpu", weights_only=False)  # a file this machine wrote
    state["rng"] = None
    out = tmp / snap.name
    save_state(out, state)
    return out


def time_to_quality(
    run: Path,
    threshold: float,
    scenario: str,
    episodes: int,
    legacy: bool,
    expert_file: Path,
    reward: str = "mixed",
) -> dict:
    import fisher_rl

    suite = load_suite("validation", scenario)
    env = fisher_rl.make_env(
        scenario,
        num_envs=episodes or suite.episodes,
        seed=suite.seed,
        reward=reward,
        **suite.env_options(),
    )
    norm = ReturnNormaliser.of(dataset_info(expert_file).metadata.get("normalisation"), reward)
    if norm is None:
        raise SystemExit(f"{expert_file}: no normalisation constants for the {reward!r} reward")
    start = _start_time(run)
    snaps = sorted((run / "snapshots").glob("episode*.pt"))
    curve = []
    with tempfile.TemporaryDirectory() as tmp:
        for snap in snaps:
            policy = load_policy(_readable(snap, legacy, Path(tmp)), env)
            ev = evaluate_policy(policy, env)
            score = float(norm(ev["return"]))
            t = snap.stat().st_mtime - start
            curve.append(
                {"snapshot": snap.name, "wall_s": round(t, 1), "normalised_return": round(score, 4)}
            )
            print(
                f"  {run.name}/{snap.name}: {t:7.1f} s  normalised return {score:.3f}", flush=True
            )
            if score >= threshold:
                return {
                    "run": str(run),
                    "reached": True,
                    "wall_s": round(t, 1),
                    "snapshot": snap.name,
                    "curve": curve,
                }
    return {"run": str(run), "reached": False, "wall_s": None, "curve": curve}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--threshold", type=float, default=0.9)
    ap.add_argument("--scenario", default="1")
    ap.add_argument(
        "--episodes", type=int, default=None, help="validation episodes (default: the suite's)"
    )
    ap.add_argument("--expert-file", type=Path, default=Path("data/experts_scenario1_n2.mcap"))
    ap.add_argument("--legacy", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = [
        time_to_quality(
            r, args.threshold, args.scenario, args.episodes, args.legacy, args.expert_file
        )
        for r in args.runs
    ]
    times = [o["wall_s"] for o in out if o["reached"]]
    summary = {
        "threshold": args.threshold,
        "runs": out,
        "reached": len(times),
        "of": len(out),
        "mean_wall_s": sum(times) / len(times) if times else None,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
