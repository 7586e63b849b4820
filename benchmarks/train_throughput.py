"""Training throughput: MADAC gradient updates/s against a plain-PyTorch SAC of the same sizes.

Reports, in one run: MADAC updates/s eager and (``--compile``) under ``torch.compile`` against the
plain baseline; that compiled and eager updates agree over 50 updates from the same seed; the
collector's env frames/s at ``num_envs`` 1, 8 and 16; and one training iteration (collect +
update at utd 0.25 on scenario 4) on the project's Trainer against the same loop in plain
PyTorch on the same env. The last line is one JSON object with every ratio.

One MADAC update = one discriminator step (BCE + gradient penalty, spectral norm) + one SAC
step (twin centralised critics, actor, alpha, soft target update) through TorchRL's
``SACLoss``.  The baseline does the same arithmetic written directly in PyTorch (same layer
sizes, same batch, Adam, the same gradient clipping, the same discriminator), so the ratio is
the cost of the TorchRL / tensordict plumbing.  Both run on the same synthetic batches, interleaved in rounds (A, B, A,
B, ...) so that a machine shared with other work slows both alike; the median round is reported.

    python benchmarks/train_throughput.py [--agents 2 --batch 256 --hidden 256 --rounds 7 --updates 30]
                                          [--compile] [--iteration-frames 2000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.discriminator import absorbing_transitions
from fisher_rl.algos.madac import MADAC, MADACConfig
from fisher_rl.envs.observation import observation_size

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])


def _batch(b, n, obs):
    td = TensorDict({
        OBS_KEY: torch.randn(b, n, obs), ACTION_KEY: LOW + (HIGH - LOW) * torch.rand(b, n, 2),
        "next": {"agents": {"observation": torch.randn(b, n, obs), "reward": torch.randn(b, n, 1)},
                 "done": torch.zeros(b, 1, dtype=torch.bool), "terminated": torch.zeros(b, 1, dtype=torch.bool),
                 "truncated": torch.zeros(b, 1, dtype=torch.bool)},
    }, [b])
    return absorbing_transitions(td, (LOW + HIGH) / 2)


def _mlp(i, o, h, depth=2, act=nn.ReLU, sn=False):
    layers, d = [], i
    for _ in range(depth):
        lin = nn.Linear(d, h)
        layers += [spectral_norm(lin) if sn else lin, act()]
        d = h
    out = nn.Linear(d, o)
    return nn.Sequential(*layers, spectral_norm(out) if sn else out)


class PlainMADAC:
    """SAC (twin centralised Q, shared per-AUV actor, learned alpha) + DAC discriminator in
    plain PyTorch: the baseline of the same sizes."""

    def __init__(self, n, obs, hidden, lr=3e-4, gamma=0.99, tau=0.005, sn=False, grad_clip=10.0):
        self.n, self.obs, self.gamma, self.tau, self.grad_clip = n, obs, gamma, tau, grad_clip
        joint = n * (obs + 1 + 2)
        self.actor = _mlp(obs, 4, hidden)
        self.q = nn.ModuleList([_mlp(joint, 1, hidden) for _ in range(2)])
        self.q_target = nn.ModuleList([_mlp(joint, 1, hidden) for _ in range(2)])
        self.q_target.load_state_dict(self.q.state_dict())
        self.disc = _mlp(joint, 1, hidden, act=nn.Tanh, sn=sn)  # as MADAC's use_spectral_norm
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.opt_q = torch.optim.Adam(self.q.parameters(), lr=lr)
        self.opt_al = torch.optim.Adam([self.log_alpha], lr=lr)
        self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=lr)
        self.half, self.mid = (HIGH - LOW) / 2, (HIGH + LOW) / 2

    def _act(self, obs):
        loc, scale = self.actor(obs * 0.05).chunk(2, -1)
        scale = F.softplus(scale + 0.5413) + 1e-4
        u = loc + scale * torch.randn_like(loc)
        a = torch.tanh(u)
        logp = (torch.distributions.Normal(loc, scale).log_prob(u) - torch.log(self.half * (1 - a.pow(2)) + 1e-6))
        return self.mid + self.half * a, logp.sum(-1).sum(-1, keepdim=True)

    def _x(self, obs, ab, act):
        return torch.cat((obs * 0.05, ab, (act - self.mid) / self.half), -1).flatten(-2)

    def update(self, b, e):
        obs, ab, act = b[OBS_KEY], b["agents", "absorbing"], b[ACTION_KEY]
        # discriminator: BCE + GP on interpolates
        xe, xp = self._x(e[OBS_KEY], e["agents", "absorbing"], e[ACTION_KEY]), self._x(obs, ab, act)
        le, lp = self.disc(xe), self.disc(xp)
        bce = 0.5 * (F.binary_cross_entropy_with_logits(le, torch.ones_like(le))
                     + F.binary_cross_entropy_with_logits(lp, torch.zeros_like(lp)))
        al = torch.rand(xe.shape[0], 1)
        xi = (al * xe + (1 - al) * xp).requires_grad_(True)
        (g,) = torch.autograd.grad(self.disc(xi).sum(), xi, create_graph=True)
        loss_d = bce + (g.norm(dim=-1) - 1).pow(2).mean()
        self.opt_d.zero_grad()
        loss_d.backward()
        self.opt_d.step()
        with torch.no_grad():
            r = self.disc(xp)
        # SAC
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            nobs, nab = b[("next", *OBS_KEY)], b["next", "agents", "absorbing"]
            na, nlogp = self._act(nobs)
            xn = self._x(nobs, nab, na)
            qn = torch.min(self.q_target[0](xn), self.q_target[1](xn)) - alpha * nlogp
            done = b["next", "terminated"].float()
            y = r + self.gamma * (1 - done) * qn
        x = self._x(obs, ab, act)
        loss_q = sum(F.mse_loss(q(x), y) for q in self.q)
        a_new, logp = self._act(obs)
        xa = self._x(obs, ab, a_new)
        qa = torch.min(self.q[0](xa), self.q[1](xa))
        loss_a = (alpha * logp - qa).mean()
        loss_al = -(self.log_alpha * (logp.detach() - 2.0 * self.n)).mean()
        for o in (self.opt_a, self.opt_q, self.opt_al):
            o.zero_grad()
        (loss_q + loss_a + loss_al).backward()
        if self.grad_clip > 0:  # as MultiAgentSAC.sac_update (SACConfig.grad_clip, default 10)
            nn.utils.clip_grad_norm_(self.q.parameters(), self.grad_clip)
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.grad_clip)
        for o in (self.opt_a, self.opt_q, self.opt_al):
            o.step()
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                pt.lerp_(p, self.tau)


def _time(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def compile_parity(agents: int, hidden: int, batch: int, updates: int = 50) -> dict:
    """Eager and compiled MADAC from the same seed on the same batches: the largest differences of
    the logged losses (relative) and of the parameters after ``updates`` updates."""
    obs = observation_size(agents, 2)
    torch.manual_seed(0)
    pol, exp = _batch(batch, agents, obs), _batch(batch, agents, obs)

    class _Buf:
        def sample(self):
            return exp

    runs, t_compile = {}, None
    for compiled in (False, True):
        torch.manual_seed(1)
        m = MADAC(MADACConfig(hidden=hidden, disc_hidden=hidden, batch_size=batch, compile=compiled), obs, agents,
                  LOW, HIGH)
        t0 = time.perf_counter()
        losses = [{k: float(v) for k, v in m.update(pol.clone(), _Buf()).items()} for _ in range(updates)]
        if compiled:
            t_compile = time.perf_counter() - t0
        runs[compiled] = (losses, [q.detach().clone() for q in m.parameters()])
    rel = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-6) for a, b in zip(runs[False][0], runs[True][0], strict=True)
              for k in a)
    par = max(float((a - b).abs().max()) for a, b in zip(runs[False][1], runs[True][1], strict=True))
    return {"updates": updates, "max_rel_loss_diff": rel, "max_param_diff": par, "compiled_wall_s": t_compile}


def _scenario4_env(num_envs: int, agents: int):
    from fisher_rl.envs.scenarios import build_scenario
    from fisher_rl.envs.tracking import TrackingEnv

    return TrackingEnv(build_scenario("4", agents, 0.08), n_agents=agents, num_envs=num_envs, seed=0)


def collection_rates(agents: int, hidden: int, num_envs=(1, 8, 16), frames: int = 3200) -> dict:
    """Env frames/s of MADAC's collection (TorchRL ``Collector``, stochastic actor, the trainer's
    ``StepCounter`` + ``RewardSum``) at each ``num_envs``."""
    from torchrl.collectors import Collector

    from fisher_rl.train import training_env

    out = {}
    for n in num_envs:
        env = _scenario4_env(n, agents)
        madac = MADAC(MADACConfig(hidden=hidden, disc_hidden=hidden), env.obs_dim, agents, env._act_low, env._act_high)
        fpb = 16 * n * max(1, 200 // (16 * n))  # ~200 frames per batch, a multiple of num_envs
        col = Collector(training_env(env), madac.actor, frames_per_batch=fpb, total_frames=-1,
                        auto_register_policy_transforms=False)
        it = iter(col)
        next(it)  # warm-up
        t0, got = time.perf_counter(), 0
        while got < frames:
            got += next(it).numel()
        out[n] = got / (time.perf_counter() - t0)
        col.shutdown()
    return out


def _plain_iteration(env, agents: int, hidden: int, frames: int, utd: float, batch: int, warmup: int) -> float:
    """The same collect + update loop in plain PyTorch on the same env: a plain actor, a tensor
    ring buffer, :class:`PlainMADAC` updates; returns its wall-clock."""
    plain = PlainMADAC(agents, env.obs_dim, hidden)
    exp = _batch(4096, agents, env.obs_dim)
    storage, n_stored, debt = None, 0, 0.0
    t0 = time.perf_counter()
    td = env.reset()
    done_frames = 0
    while done_frames < frames:
        with torch.no_grad():
            a, _ = plain._act(td[OBS_KEY])
        td[ACTION_KEY] = a
        step, td = env.step_and_maybe_reset(td)
        flat = absorbing_transitions(step.reshape(-1).select(*_STEP_KEYS), (LOW + HIGH) / 2)
        if storage is None:
            storage = flat[:1].expand(frames + flat.shape[0]).clone()
        storage[n_stored:n_stored + flat.shape[0]] = flat
        n_stored += flat.shape[0]
        done_frames += flat.shape[0]
        if done_frames >= warmup:
            debt += utd * flat.shape[0]
            while debt >= 1:
                debt -= 1
                idx = torch.randint(n_stored, (batch,))
                plain.update(storage[idx], exp[torch.randint(exp.shape[0], (batch,))])
    return time.perf_counter() - t0


_STEP_KEYS = (OBS_KEY, ACTION_KEY, ("next", *OBS_KEY), ("next", "agents", "reward"), ("next", "done"),
              ("next", "terminated"), ("next", "truncated"))


def iteration_ratio(agents: int, hidden: int, frames: int, num_envs: int = 8, utd: float = 0.25,
                    batch: int = 256, compiled: bool = False) -> dict:
    """Wall-clock of ``frames`` env frames of MADAC training (collect + update at ``utd``) on the
    project's Trainer, against :func:`_plain_iteration`; both per 10,000 frames."""
    from fisher_rl.algos.madac import train_madac

    warmup = min(1000, frames // 4)
    env = _scenario4_env(num_envs, agents)
    expert = _batch(4096, agents, env.obs_dim)
    cfg = MADACConfig(hidden=hidden, disc_hidden=hidden, batch_size=batch, utd=utd, warmup_steps=warmup,
                      total_frames=frames, episodes=10**6, eval_interval=0, checkpoint_interval=0, progress=False,
                      logger="none", compile=compiled, num_threads=torch.get_num_threads())
    t0 = time.perf_counter()
    train_madac(cfg, env, expert, seed=0)
    ours = time.perf_counter() - t0
    plain = _plain_iteration(_scenario4_env(num_envs, agents), agents, hidden, frames, utd, batch, warmup)
    scale = 10_000 / frames
    return {"ours_s_per_10k": ours * scale, "plain_s_per_10k": plain * scale, "over_plain": plain / ours}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--spectral-norm", action="store_true", help="spectral norm in both discriminators")
    p.add_argument("--no-maigdt", action="store_true", help="skip MAIGDT's sequences/s and inference time")
    p.add_argument("--compile", action="store_true", help="also time MADAC under torch.compile and check parity")
    p.add_argument("--iteration-frames", type=int, default=2000, help="env frames of the training-iteration timing (0: skip)")
    p.add_argument("--no-collection", action="store_true", help="skip the collection frames/s")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    obs = observation_size(a.agents, 2)
    torch.manual_seed(0)
    pol, exp = _batch(a.batch, a.agents, obs), _batch(a.batch, a.agents, obs)
    cfg = MADACConfig(hidden=a.hidden, disc_hidden=a.hidden, batch_size=a.batch, use_spectral_norm=a.spectral_norm)
    madac = MADAC(cfg, obs, a.agents, LOW, HIGH)
    plain = PlainMADAC(a.agents, obs, a.hidden, sn=a.spectral_norm, grad_clip=cfg.grad_clip)

    class _Buf:
        def sample(self):
            return exp

    runs = {
        "MADAC (TorchRL SACLoss + discriminator)": lambda: madac.update(pol.clone(), _Buf()),
        "MADAC SAC step only (SACLoss)": lambda: madac.update_policy(pol.clone()),
        "plain PyTorch SAC + discriminator": lambda: plain.update(pol, exp),
    }
    t_compile = None
    if a.compile:
        torch.manual_seed(0)
        compiled = MADAC(MADACConfig(hidden=a.hidden, disc_hidden=a.hidden, batch_size=a.batch,
                                     use_spectral_norm=a.spectral_norm, compile=True), obs, a.agents, LOW, HIGH)
        runs["MADAC compiled (torch.compile SAC step)"] = lambda: compiled.update(pol.clone(), _Buf())
        t0 = time.perf_counter()
        _time(runs["MADAC compiled (torch.compile SAC step)"], 3)
        t_compile = time.perf_counter() - t0
    for fn in runs.values():  # warm-up
        _time(fn, 3)
    rates = {k: [] for k in runs}
    for _ in range(a.rounds):
        for k, fn in runs.items():
            rates[k].append(_time(fn, a.updates))
    med = {k: statistics.median(v) for k, v in rates.items()}
    base = med["plain PyTorch SAC + discriminator"]
    print(f"N={a.agents} batch={a.batch} hidden={a.hidden} threads={a.threads} spectral_norm={a.spectral_norm}, median of {a.rounds} interleaved "
          f"rounds of {a.updates} updates")
    for k, v in med.items():
        print(f"  {k:<42} {v:7.1f} updates/s   {v / base:5.2f}x plain")
    ratios = {"madac_eager_over_plain": med["MADAC (TorchRL SACLoss + discriminator)"] / base}
    if a.compile:
        ratios["madac_compiled_over_plain"] = med["MADAC compiled (torch.compile SAC step)"] / base
        print(f"  first compiled updates (compilation): {t_compile:.0f} s")
        par = compile_parity(a.agents, 16, 32)
        ratios["compile_parity_max_rel_loss_diff"] = par["max_rel_loss_diff"]
        print(f"  compiled vs eager over {par['updates']} updates (hidden 16, batch 32, same seed): losses within "
              f"{par['max_rel_loss_diff']:.1e} (relative), parameters within {par['max_param_diff']:.1e}")
    if not a.no_collection:
        rates = collection_rates(a.agents, a.hidden)
        for n, r in rates.items():
            print(f"  collection, scenario 4, num_envs={n:<3} {r:8.0f} env frames/s")
            ratios[f"collect_frames_per_s_envs{n}"] = r
    if a.iteration_frames:
        it = iteration_ratio(a.agents, a.hidden, a.iteration_frames)
        print(f"  training iteration (num_envs 8, utd 0.25, scenario 4): ours {it['ours_s_per_10k']:.0f} s, plain "
              f"{it['plain_s_per_10k']:.0f} s per 10,000 frames ({it['over_plain']:.2f}x plain)")
        ratios["iteration_over_plain"] = it["over_plain"]
    if not a.no_maigdt:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).parent))
        from maigdt_throughput import maigdt_throughput

        m = maigdt_throughput(n_agents=a.agents, threads=a.threads)
        steps = ", ".join(f"{e} env(s) {ms:.1f} ms" for e, ms in m["step_ms"].items())
        print(f"MAIGDT (default size, N={a.agents}): {m['sequences_per_s']:.0f} training sequences/s "
              f"({m['update_ms']:.0f} ms per update); policy per env step: {steps}")
    print(json.dumps({k: float(f"{v:.4g}") for k, v in ratios.items()}))


if __name__ == "__main__":
    main()
