"""Env-steps/s of TrackingEnv vs TorchRL's VmasEnv through the same step loop.

    python benchmarks/env_throughput.py [--quick] [--compile] [--threads 2] [--tiny]

Both envs run ``env.step_and_maybe_reset`` with a fixed in-bounds action (set once per step),
so the loop measures each env's step + TorchRL plumbing + auto-reset, not the policy.
Env-steps/s = num_envs x steps / wall time.  Prints one table, the cost growth with the number
of AUVs, and a last line with one JSON object of the rates and ratios. ``--tiny`` runs a few
steps at 1 and 4 envs (a smoke test, not a benchmark).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

import fisher_rl


def _loop(env, action_key, steps: int, warmup: int) -> float:
    td = env.reset()
    action = env.full_action_spec[action_key].rand()
    for _ in range(warmup):
        td.set(action_key, action)
        _, td = env.step_and_maybe_reset(td)
    t0 = time.perf_counter()
    for _ in range(steps):
        td.set(action_key, action)
        _, td = env.step_and_maybe_reset(td)
    return env.batch_size[0] * steps / (time.perf_counter() - t0)


def _steps_for(num_envs: int, quick: bool | str) -> int:
    if quick == "tiny":
        return 5
    base = 300 if quick else 1500
    return max(20, int(base * min(1.0, 64 / num_envs) ** 0.5)) if num_envs > 1 else base


def ours(
    num_envs: int, n_agents: int = 2, compile: bool = False, quick: bool | str = False
) -> float:
    env = fisher_rl.make_env(4, num_envs=num_envs, n_agents=n_agents, compile=compile)
    warm = 2 if quick == "tiny" else 30 if compile else 10
    return _loop(env, ("agents", "action"), _steps_for(num_envs, quick), warm)


def vmas(num_envs: int, quick: bool | str = False) -> float | None:
    try:
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    try:
        env = VmasEnv(
            "simple_spread",
            num_envs=num_envs,
            continuous_actions=True,
            n_agents=2,
            max_steps=1000,
            seed=0,
        )
    except Exception as err:  # vmas not installed (optional `bench` extra)
        print(f"VmasEnv unavailable: {err}")
        return None
    key = env.action_keys[0]
    return _loop(env, key, _steps_for(num_envs, quick), 2 if quick == "tiny" else 10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (noisier)")
    ap.add_argument("--compile", action="store_true", help="also time EnvConfig.compile=True")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tiny", action="store_true", help="a few steps at 1 and 4 envs: a smoke test")
    args = ap.parse_args()
    quick = "tiny" if args.tiny else args.quick
    sizes, growth = ((1, 4), (2, 3)) if args.tiny else ((1, 64, 1024, 4096), (2, 4, 8))
    growth_envs = 4 if args.tiny else 1024
    torch.set_num_threads(args.threads)
    out = {}
    print(f"torch {torch.__version__}, {args.threads} threads, scenario 4, n_agents = 2")
    print(
        f"{'num_envs':>8} {'fisher_rl':>12} {'compiled':>12} {'VmasEnv':>12} "
        f"{'ratio':>7} {'ratio(c)':>8}"
    )
    for b in sizes:
        a = ours(b, quick=quick)
        c = ours(b, compile=True, quick=quick) if args.compile else None
        v = vmas(b, quick=quick)
        ratio = f"{a / v:7.2f}" if v else "    n/a"
        ratio_c = f"{c / v:8.2f}" if (v and c) else "     n/a"
        cs = f"{c:12,.0f}" if c else "           -"
        vs = f"{v:12,.0f}" if v else "           -"
        print(f"{b:>8} {a:12,.0f} {cs} {vs} {ratio} {ratio_c}", flush=True)
        out[f"envs{b}_steps_per_s"] = a
        if v:
            out[f"envs{b}_over_vmas"] = a / v
        if v and c:
            out[f"envs{b}_compiled_over_vmas"] = c / v
    print(f"\ncost growth with n_agents (num_envs = {growth_envs}, eager):")
    base = None
    for n in growth:
        r = ours(growth_envs, n_agents=n, quick=quick)
        base = base or r
        print(
            f"  n_agents = {n}: {r:12,.0f} env-steps/s  ({base / r:4.2f}x the time of n = 2)",
            flush=True,
        )
        out[f"agents{n}_time_over_agents2"] = base / r
    print(json.dumps({k: float(f"{v:.4g}") for k, v in out.items()}))


if __name__ == "__main__":
    main()
