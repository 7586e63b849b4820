"""Training throughput: MADAC gradient updates/s against a plain-PyTorch SAC of the same sizes.

One MADAC update = one discriminator step (BCE + gradient penalty, spectral norm) + one SAC
step (twin centralised critics, actor, alpha, soft target update) through TorchRL's
``SACLoss``.  The baseline does the same arithmetic written directly in PyTorch (same layer
sizes, same batch, Adam, the same gradient clipping, the same discriminator), so the ratio is
the cost of the TorchRL / tensordict plumbing.  Both run on the same synthetic batches, interleaved in rounds (A, B, A,
B, ...) so that a machine shared with other work slows both alike; the median round is reported.

    python benchmarks/train_throughput.py [--agents 2 --batch 256 --hidden 256 --rounds 7 --updates 30]
"""

from __future__ import annotations

import argparse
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
    print(f"  ratio MADAC / plain (target >= 0.8): {med['MADAC (TorchRL SACLoss + discriminator)'] / base:.2f}")
    if not a.no_maigdt:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).parent))
        from maigdt_throughput import maigdt_throughput

        m = maigdt_throughput(n_agents=a.agents, threads=a.threads)
        steps = ", ".join(f"{e} env(s) {ms:.1f} ms" for e, ms in m["step_ms"].items())
        print(f"MAIGDT (default size, N={a.agents}): {m['sequences_per_s']:.0f} training sequences/s "
              f"({m['update_ms']:.0f} ms per update); policy per env step: {steps}")


if __name__ == "__main__":
    main()
