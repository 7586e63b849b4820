"""Env-steps/s of ``gymnasium.make_vec("fisher_rl/Tracking-v0", n)``: the native vector env (the
id's ``vector_entry_point``, one batched TrackingEnv) against Gymnasium's ``SyncVectorEnv`` of
single envs, at 64 and 1,024 envs.

    python benchmarks/gym_vector_throughput.py [--quick] [--threads 1] [--tiny]

Both run the same loop: ``step`` with a fixed in-bounds action batch (autoreset on, Gymnasium's
default ``NEXT_STEP``), after a warm-up. Env-steps/s = num_envs x steps / wall time. Prints one
JSON line with each rate and the ratio native / sync. ``--tiny`` runs 2 and 4 envs for a few
steps (a smoke test, not a benchmark).
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np
import torch

import fisher_rl  # noqa: F401 - registers fisher_rl/Tracking-v0
from fisher_rl.envs.gym_env import ENV_ID


def rate(envs, steps: int, warmup: int = 3) -> float:
    """Env-steps/s of ``envs.step`` over ``steps`` calls."""
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    space = envs.single_action_space
    action = rng.uniform(space.low, space.high, size=envs.action_space.shape).astype(np.float32)
    for _ in range(warmup):
        envs.step(action)
    t0 = time.perf_counter()
    for _ in range(steps):
        envs.step(action)
    return envs.num_envs * steps / (time.perf_counter() - t0)


def measure(num_envs: int, quick: bool, tiny: bool = False) -> dict:
    native = gymnasium.make_vec(ENV_ID, num_envs, vectorization_mode="vector_entry_point")
    sync = gymnasium.make_vec(ENV_ID, num_envs, vectorization_mode="sync")
    sync_steps = 3 if tiny else max(2, (60 if quick else 200) * 64 // num_envs)
    native_steps = 3 if tiny else 50 if quick else 200
    native_rate = rate(native, native_steps)
    sync_rate = rate(sync, sync_steps)
    native.close()
    sync.close()
    return {
        "num_envs": num_envs,
        "native_env_steps_per_s": round(native_rate),
        "sync_env_steps_per_s": round(sync_rate),
        "ratio": round(native_rate / sync_rate, 1),
        "native_steps": native_steps,
        "sync_steps": sync_steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--tiny", action="store_true", help="2 and 4 envs, 3 steps: a smoke test")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = [measure(n, args.quick, args.tiny) for n in ((2, 4) if args.tiny else (64, 1024))]
    print(
        json.dumps(
            {
                "benchmark": "gym_vector_throughput",
                "env": ENV_ID,
                "scenario": 1,
                "n_agents": 2,
                "autoreset_mode": "NextStep",
                "threads": args.threads,
                "results": rows,
            }
        )
    )


if __name__ == "__main__":
    main()
