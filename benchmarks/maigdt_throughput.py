"""MAIGDT throughput: training sequences/s and policy inference time per env step.

Synthetic data with the TrackingEnv's shapes (N AUVs, obs of eq. 10), one thread.  Another
benchmark can call :func:`maigdt_throughput` directly. The last line is one JSON object of the
rates; ``--tiny`` runs a toy model for two updates (a smoke test, not a benchmark).

    python benchmarks/maigdt_throughput.py [--updates 10 --envs 1 1024 --steps 20]
        [--set embed=64 ...] [--tiny]
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tensordict import TensorDict

from fisher_rl.algos.common import OBS_KEY
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.maigdt import MAIGDT, MAIGDTConfig, MAIGDTPolicy
from fisher_rl.envs.observation import observation_size
from fisher_rl.train import ExperimentConfig


def maigdt_throughput(
    cfg: MAIGDTConfig | None = None,
    n_agents: int = 2,
    updates: int = 10,
    envs: tuple[int, ...] = (1, 1024),
    steps: int = 20,
    threads: int = 1,
    batch: int = 64,
) -> dict:
    """``{"sequences_per_s", "update_ms", "step_ms": {num_envs: ms per env step}}``
    (best of runs)."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = cfg or MAIGDTConfig()
    obs_dim = observation_size(n_agents, 2)
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    agent = MAIGDT(
        cfg,
        AgentSpecs(n_agents, obs_dim, low, high),
        ExperimentConfig(batch_size=batch, updates=updates + 1),
    )
    b, k = batch, cfg.context
    batch = TensorDict(
        {
            "agents": TensorDict(
                {
                    "observation": 20.0 * torch.randn(b, cfg.slice_len, n_agents, obs_dim),
                    "action": low + (high - low) * torch.rand(b, k, n_agents, 2),
                },
                [b],
            )
        },
        [b],
    )
    agent.update(batch)  # warm-up
    times = []
    for _ in range(updates):
        t0 = time.perf_counter()
        agent.update(batch)
        times.append(time.perf_counter() - t0)
    update_s = sorted(times)[len(times) // 2]  # median
    out = {"sequences_per_s": b / update_s, "update_ms": 1e3 * update_s, "step_ms": {}}
    expert = 20.0 * torch.randn(200, n_agents, obs_dim)
    for e in envs:
        pol = MAIGDTPolicy(agent.policy_model, expert)
        td = TensorDict(
            {OBS_KEY: 20.0 * torch.randn(e, n_agents, obs_dim), "time": torch.zeros(e, 1)}, [e]
        )
        pol(td)  # the reset step
        td.set("time", torch.ones(e, 1))
        per = []
        for _ in range(steps):  # past K steps the context is full and slides
            t0 = time.perf_counter()
            pol(td)
            per.append(time.perf_counter() - t0)
        out["step_ms"][e] = 1e3 * sorted(per)[len(per) // 2]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--envs", type=int, nargs="+", default=[1, 1024])
    p.add_argument("--steps", type=int, default=25)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--batch", type=int, default=64, help="sequences per update")
    p.add_argument(
        "--set", nargs="*", default=[], help="MAIGDTConfig overrides, e.g. embed=64 phi_layers=1"
    )
    p.add_argument("--tiny", action="store_true", help="a toy model, 2 updates, 1 and 2 envs")
    a = p.parse_args()
    over = {"embed": 16, "phi_embed": 8, "context": 4} if a.tiny else {}
    if a.tiny:
        a.updates, a.envs, a.steps, a.batch = 2, [1, 2], 2, 4
    for item in a.set:
        key, val = item.split("=", 1)
        over[key] = (
            type(getattr(MAIGDTConfig, key))(val)
            if key != "share_params"
            else val.lower() == "true"
        )
    cfg = MAIGDTConfig(**over)
    r = maigdt_throughput(cfg, a.agents, a.updates, tuple(a.envs), a.steps, a.threads, a.batch)
    sizes = (
        f"K={cfg.context} embed={cfg.embed}x{cfg.n_layers} "
        f"phi={cfg.phi_embed}x{cfg.phi_layers} z={cfg.z_dim}"
    )
    print(
        f"MAIGDT N={a.agents} {sizes} batch={a.batch} threads={a.threads}: "
        f"{r['sequences_per_s']:.1f} sequences/s ({r['update_ms']:.1f} ms/update)"
    )
    for e, ms in r["step_ms"].items():
        print(f"  policy, {e} env(s): {ms:.2f} ms per env step ({1e3 * e / ms:.0f} env-steps/s)")
    out = {
        "sequences_per_s": r["sequences_per_s"],
        "update_ms": r["update_ms"],
        **{f"step_ms_envs{e}": ms for e, ms in r["step_ms"].items()},
    }
    print(json.dumps({k: float(f"{v:.4g}") for k, v in out.items()}))


if __name__ == "__main__":
    main()
