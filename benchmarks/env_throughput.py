"""Env-steps/s of TrackingEnv vs TorchRL's VmasEnv through the same step loop.

    python benchmarks/env_throughput.py [--quick] [--compile] [--threads 2]

Both envs run ``env.step_and_maybe_reset`` with a fixed in-bounds action (set once per step),
so the loop measures each env's step + TorchRL plumbing + auto-reset, not the policy.
Env-steps/s = num_envs x steps / wall time.  Prints one table and the ratios the issue names.
"""

from __future__ import annotations

import argparse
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


def _steps_for(num_envs: int, quick: bool) -> int:
    base = 300 if quick else 1500
    return max(20, int(base * min(1.0, 64 / num_envs) ** 0.5)) if num_envs > 1 else base


def ours(num_envs: int, n_agents: int = 2, compile: bool = False, quick: bool = False) -> float:
    env = fisher_rl.make_env(4, num_envs=num_envs, n_agents=n_agents, compile=compile)
    warm = 30 if compile else 10
    return _loop(env, ("agents", "action"), _steps_for(num_envs, quick), warm)


def vmas(num_envs: int, quick: bool = False) -> float | None:
    try:
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    try:
        env = VmasEnv("simple_spread", num_envs=num_envs, continuous_actions=True, n_agents=2,
                      max_steps=1000, seed=0)
    except Exception as err:  # vmas not installed (optional `bench` extra)
        print(f"VmasEnv unavailable: {err}")
        return None
    key = env.action_keys[0]
    return _loop(env, key, _steps_for(num_envs, quick), 10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (noisier)")
    ap.add_argument("--compile", action="store_true", help="also time EnvConfig.compile=True")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, scenario 4, n_agents = 2")
    print(f"{'num_envs':>8} {'fisher_rl':>12} {'compiled':>12} {'VmasEnv':>12} {'ratio':>7} {'ratio(c)':>8}")
    for b in (1, 64, 1024, 4096):
        a = ours(b, quick=args.quick)
        c = ours(b, compile=True, quick=args.quick) if args.compile else None
        v = vmas(b, quick=args.quick)
        ratio = f"{a / v:7.2f}" if v else "    n/a"
        ratio_c = f"{c / v:8.2f}" if (v and c) else "     n/a"
        cs = f"{c:12,.0f}" if c else "           -"
        vs = f"{v:12,.0f}" if v else "           -"
        print(f"{b:>8} {a:12,.0f} {cs} {vs} {ratio} {ratio_c}", flush=True)
    print("\ncost growth with n_agents (num_envs = 1024, eager):")
    base = None
    for n in (2, 4, 8):
        r = ours(1024, n_agents=n, quick=args.quick)
        base = base or r
        print(f"  n_agents = {n}: {r:12,.0f} env-steps/s  ({base / r:4.2f}x the time of n = 2)", flush=True)


if __name__ == "__main__":
    main()
