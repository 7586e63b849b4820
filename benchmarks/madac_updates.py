"""MADAC update throughput: discriminator + SAC updates per second at the paper's sizes.

Synthetic replay data with the TrackingEnv's shapes (N AUVs, obs of eq. 10), one thread.

    python benchmarks/madac_updates.py [--agents 2 --batch 256 --hidden 256 --updates 100]
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict

from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.discriminator import absorbing_transitions
from fisher_rl.algos.madac import MADAC, MADACConfig
from fisher_rl.envs.observation import observation_size


def _batch(b, n, obs, low, high):
    td = TensorDict({
        OBS_KEY: torch.randn(b, n, obs), ACTION_KEY: low + (high - low) * torch.rand(b, n, 2),
        "next": {OBS_KEY: torch.randn(b, n, obs), "done": torch.zeros(b, 1, dtype=torch.bool),
                 "terminated": torch.zeros(b, 1, dtype=torch.bool), "truncated": torch.zeros(b, 1, dtype=torch.bool)},
    }, [b])
    return absorbing_transitions(td, (low + high) / 2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--updates", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    obs = observation_size(a.agents, 2)
    for mode in ("centralized", "decentralized"):
        torch.manual_seed(0)
        cfg = MADACConfig(discriminator=mode, hidden=a.hidden, disc_hidden=a.hidden, batch_size=a.batch)
        agent = MADAC(cfg, obs, a.agents, low, high)
        pol, exp = _batch(a.batch, a.agents, obs, low, high), _batch(a.batch, a.agents, obs, low, high)
        for _ in range(5):  # warm-up
            agent.update_discriminator(pol, exp)
            agent.update_policy(pol.clone())
        t_d = t_s = 0.0
        for _ in range(a.updates):
            t0 = time.perf_counter()
            agent.update_discriminator(pol, exp)
            t1 = time.perf_counter()
            agent.update_policy(pol.clone())
            t2 = time.perf_counter()
            t_d += t1 - t0
            t_s += t2 - t1
        n = a.updates
        print(f"{mode:>13}: N={a.agents} batch={a.batch} hidden={a.hidden} threads={a.threads}: "
              f"{n / (t_d + t_s):6.1f} updates/s (discriminator {1e3 * t_d / n:5.1f} ms, SAC {1e3 * t_s / n:5.1f} ms)")


if __name__ == "__main__":
    main()
