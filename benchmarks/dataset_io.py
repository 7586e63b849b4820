"""Dataset I/O benchmark: MCAP (zstd, lz4, none) against torch.save/torch.load.

Synthetic simulator-like data (smooth AUV and target trajectories, observations,
actions and rewards derived from them), so that compressibility is realistic:
neither random noise nor zeros. Prints write/read throughput, file sizes, the
ratios to torch.save/torch.load, and the peak memory of ``read_dataset`` and of
``iter_episodes`` measured in fresh subprocesses.

    python benchmarks/dataset_io.py [--episodes 100 --steps 1000 --agents 2] [--no-memory] [--tiny]

Targets: zstd file <= 0.7x the torch.save size; read throughput >= 0.25x torch.load's. The last
line is one JSON object of the ratios. ``--tiny`` writes 2 episodes of 20 steps once and skips
the peak-memory subprocesses (a smoke test, not a benchmark).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from fisher_rl.data import dataset_info, read_dataset, write_dataset


def synthetic(
    n_episodes: int = 100, steps: int = 1000, n_agents: int = 2, seed: int = 0, dt: float = 0.1
) -> TensorDict:
    """A TED dataset shaped like the tracking env's: [E*L] steps, N AUVs,
    obs size 4 + 4(N-1) + 4."""
    g = torch.Generator().manual_seed(seed)
    E, L, N = n_episodes, steps, n_agents
    t = torch.arange(L + 1, dtype=torch.float64) * dt  # one extra step feeds "next"

    def smooth(*shape: int, amp: float) -> torch.Tensor:
        """[E, L+1, *shape]: a sum of 3 slow sinusoids per component."""
        f = 0.005 + 0.05 * torch.rand(E, 1, *shape, 3, generator=g, dtype=torch.float64)
        ph = 2 * math.pi * torch.rand(E, 1, *shape, 3, generator=g, dtype=torch.float64)
        a = amp * torch.rand(E, 1, *shape, 3, generator=g, dtype=torch.float64)
        tt = t.view(1, L + 1, *([1] * len(shape)), 1)
        return (a * torch.sin(2 * math.pi * f * tt + ph)).sum(-1)

    vel = smooth(N, 2, amp=1.0) + 0.5  # [E, L+1, N, 2]
    pos = 50 * torch.randn(E, 1, N, 2, generator=g, dtype=torch.float64) + torch.cumsum(vel * dt, 1)
    heading = torch.atan2(vel[..., 1], vel[..., 0]).unsqueeze(-1)  # [E, L+1, N, 1]
    omega = torch.diff(heading, dim=1, prepend=heading[:, :1]) / dt
    tvel = smooth(2, amp=0.6) + 0.3
    tpos = 50 * torch.randn(E, 1, 2, generator=g, dtype=torch.float64) + torch.cumsum(tvel * dt, 1)

    others = [torch.cat([pos.roll(-k, 2) - pos, vel.roll(-k, 2) - vel], -1) for k in range(1, N)]
    obs = torch.cat(
        [
            pos,
            heading.cos(),
            heading.sin(),
            *others,
            tpos.unsqueeze(2) - pos,
            tvel.unsqueeze(2).expand_as(vel),
        ],
        -1,
    )  # [E, L+1, N, 4 + 4(N-1) + 4]
    speed = vel.norm(dim=-1, keepdim=True)
    action = torch.tanh(torch.cat([speed - 1.0, omega], -1))
    dist = (tpos.unsqueeze(2) - pos).norm(dim=-1, keepdim=True)
    reward = -dist / 100.0

    def now(x):  # steps 0..L-1 of every episode, flattened to [E*L, ...], float32
        return x[:, :L].reshape(E * L, *x.shape[2:]).float()

    def nxt(x):
        return x[:, 1:].reshape(E * L, *x.shape[2:]).float()

    T = E * L
    last = torch.zeros(E, L, 1, dtype=torch.bool)
    last[:, -1] = True
    last = last.reshape(T, 1)
    agents = {"batch_size": [T, N]}
    return TensorDict(
        {
            "episode": torch.arange(E).repeat_interleave(L),
            "step_count": torch.arange(L).repeat(E).unsqueeze(-1),
            "agents": TensorDict(
                {
                    "observation": now(obs),
                    "action": now(action),
                    "position": now(pos),
                    "heading": now(heading),
                    "velocity": now(torch.cat([vel, omega], -1)),
                },
                **agents,
            ),
            "target": {"position": now(tpos), "velocity": now(tvel)},
            "next": {
                "agents": TensorDict(
                    {
                        "observation": nxt(obs),
                        "reward": nxt(reward),
                        "position": nxt(pos),
                        "heading": nxt(heading),
                    },
                    **agents,
                ),
                "target": {"position": nxt(tpos)},
                "done": last.clone(),
                "terminated": torch.zeros(T, 1, dtype=torch.bool),
                "truncated": last.clone(),
            },
        },
        batch_size=[T],
    )


def best_of(n: int, fn) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def peak_rss_mb(code: str) -> float:
    """Peak resident memory of a fresh interpreter running ``code``."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(
            filter(
                None,
                [str(Path(__file__).resolve().parents[1] / "src"), os.environ.get("PYTHONPATH")],
            )
        ),
    }
    cmd = [sys.executable, "-c", code]
    if shutil.which("/usr/bin/time"):
        out = subprocess.run(
            ["/usr/bin/time", "-v", *cmd], env=env, capture_output=True, text=True, check=True
        )
        return (
            int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", out.stderr).group(1))
            / 1024
        )
    import resource

    subprocess.run(cmd, env=env, check=True)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # max over children so far


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    ap.add_argument("--tiny", action="store_true", help="2 episodes x 20 steps, no memory part")
    args = ap.parse_args()
    if args.tiny:
        args.episodes, args.steps, args.repeat, args.no_memory = 2, 20, 1, True
    ratios: dict[str, float] = {}

    td = synthetic(args.episodes, args.steps, args.agents)
    T = td.batch_size[0]
    decoded = sum(v.numel() * v.element_size() for v in td.values(True, True))
    MB = 1e6
    meta = {
        "dt": 0.1,
        "n_agents": args.agents,
        "scenario": {"obstacles": [[0.0, 0.0, 5.0], [40.0, -20.0, 8.0]]},
    }
    print(f"dataset: {args.episodes} episodes x {args.steps} steps x {args.agents} AUVs = {T} "
          f"transitions, {decoded / MB:.1f} MB decoded ({decoded / T:.0f} B/step), "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")  # fmt: skip

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pt = tmp / "data.pt"
        paths = {c: tmp / f"data-{c}.mcap" for c in ("zstd", "lz4", "none")}
        writers = {"torch.save": lambda: torch.save(td, pt)}
        writers |= {
            c: (lambda c=c: write_dataset(paths[c], td, meta, compression=c, overwrite=True))
            for c in paths
        }
        readers = {"torch.save": lambda: torch.load(pt, weights_only=False)}
        readers |= {c: (lambda c=c: read_dataset(paths[c])) for c in paths}
        # Interleaved rounds, best of each: the machine may be shared, and
        # this keeps the ratios fair.
        w_best = {k: math.inf for k in writers}
        r_best = {k: math.inf for k in readers}
        for _ in range(args.repeat):
            for k, fn in writers.items():
                w_best[k] = min(w_best[k], best_of(1, fn))
        for _ in range(3 * args.repeat):
            for k, fn in readers.items():
                r_best[k] = min(r_best[k], best_of(1, fn))
        size_pt = pt.stat().st_size
        w_pt, r_pt = w_best["torch.save"], r_best["torch.save"]
        rows = [("torch.save", size_pt, w_pt, r_pt)]
        rows += [(f"mcap {c}", paths[c].stat().st_size, w_best[c], r_best[c]) for c in paths]
        no_scene = write_dataset(tmp / "noscene.mcap", td, meta, foxglove_every=0).stat().st_size
        out = read_dataset(tmp / "data-zstd.mcap")
        assert all(torch.equal(out.get(k), td.get(k)) for k in td.keys(True, True)), (
            "round trip failed"
        )

        print(f"\n{'format':<12} {'size MB':>8} {'x save':>7} "
              f"{'write tr/s':>11} {'write MB/s':>10} "
              f"{'read tr/s':>11} {'read MB/s':>10} {'x load':>7}")  # fmt: skip
        for name, size, w, r in rows:
            print(f"{name:<12} {size / MB:8.2f} {size / size_pt:7.3f} "
                  f"{T / w:11.3g} {decoded / MB / w:10.0f} "
                  f"{T / r:11.3g} {decoded / MB / r:10.0f} {r_pt / r:7.3f}")  # fmt: skip
        print(f"(Foxglove scene channel, every 10th step: {(rows[1][1] - no_scene) / MB:.2f} MB of "
              "the zstd file; MB/s are decoded bytes; 'x load' = read throughput / torch.load "
              "throughput)")  # fmt: skip

        ratios.update(
            {
                f"{name.replace(' ', '_').replace('.', '_')}_size_over_save": size / size_pt
                for name, size, _, _ in rows[1:]
            }
        )
        ratios.update(
            {
                f"{name.replace(' ', '_').replace('.', '_')}_read_over_load": r_pt / r
                for name, _, _, r in rows[1:]
            }
        )
        zpath = tmp / "data-zstd.mcap"
        if args.no_memory:
            _targets(rows, size_pt, r_pt, zpath, T, args.episodes, ratios)
            return
        base = peak_rss_mb(f"from fisher_rl.data import dataset_info; dataset_info({str(zpath)!r})")
        full = peak_rss_mb(
            f"from fisher_rl.data import read_dataset; td = read_dataset({str(zpath)!r})"
        )
        stream = peak_rss_mb(
            "from fisher_rl.data import iter_episodes\nfor ep in "
            f"iter_episodes({str(zpath)!r}): pass"
        )
        load = peak_rss_mb(
            f"import torch, fisher_rl.data; td = torch.load({str(pt)!r}, weights_only=False)"
        )
        print(
            f"\npeak RSS above a fresh interpreter that imported fisher_rl.data ({base:.0f} MiB):"
        )
        print(
            f"  read_dataset  {full - base:7.1f} MiB  ({(full - base) * 2**20 / decoded:.2f}x the "
            f"{decoded / 2**20:.1f} MiB decoded)"
        )
        print(
            f"  iter_episodes {stream - base:7.1f} MiB  (one episode is "
            f"{decoded / args.episodes / 2**20:.2f} MiB)"
        )
        print(f"  torch.load    {load - base:7.1f} MiB")
        ratios.update(
            read_dataset_peak_over_decoded=(full - base) * 2**20 / decoded,
            iter_episodes_peak_mib=stream - base,
        )
        _targets(rows, size_pt, r_pt, zpath, T, args.episodes, ratios)


def _targets(rows, size_pt, r_pt, zpath, n_steps, n_episodes, out) -> None:
    z, size_z, r_z = rows[1][0], rows[1][1], rows[1][3]
    ok_size, ok_read = size_z <= 0.7 * size_pt, r_pt / r_z >= 0.25
    print(
        f"\ntargets: {z} size {size_z / size_pt:.3f}x torch.save "
        f"(<= 0.7: {'ok' if ok_size else 'MISSED'}), read {r_pt / r_z:.3f}x torch.load "
        f"(>= 0.25: {'ok' if ok_read else 'MISSED'})"
    )
    info = dataset_info(zpath)
    assert info.n_steps == n_steps and info.n_episodes == n_episodes
    print(json.dumps({k: float(f"{v:.4g}") for k, v in out.items()}))


if __name__ == "__main__":
    main()
