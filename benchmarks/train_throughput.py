"""Training throughput: MADAC gradient updates/s against a plain-PyTorch SAC of the same sizes.

Reports, in one run: MADAC updates/s with the default settings and with each speed setting of
the SAC learner (``SACConfig.deactivate_vmap``, ``group_optimizers``, ``compile`` with each
``compile_scope``) against the plain baseline, and what each setting bought over the defaults;
the discriminator step and the SAC step timed apart; that the fast settings and the defaults
agree over a few updates from the same seed; the collector's env frames/s at ``num_envs`` 1, 8
and 16; one training iteration (collect + update at utd 0.25 on scenario 4) on the project's
Trainer against the same loop in plain PyTorch on the same env; and MAIGDT's sequences/s. The
last line is one JSON object with every ratio.

One MADAC update = one discriminator step (BCE + gradient penalty, spectral norm) + one SAC
step (twin centralised critics, actor, alpha, soft target update) through TorchRL's
``SACLoss``. The baseline does the same arithmetic written directly in PyTorch (same layer
sizes, same batch, Adam, the same gradient clipping, the same discriminator; the actor's loss
reads the critics without training them, as ``SACLoss`` does), so the ratio is the cost of the
TorchRL / tensordict plumbing. All runs use the same synthetic batches, interleaved in rounds
(A, B, C, A, B, C, ...) so that a machine shared with other work slows them alike; a ratio is
the median over rounds of the two rates measured in the same round. ``--profile`` adds the time
in ATen operators per update (torch.profiler) of MADAC and of the baseline, which splits the gap
into arithmetic and dispatch.

    python benchmarks/train_throughput.py [--agents 2 --batch 256 --hidden 256 --rounds 21]
        [--updates 6] [--compile | --no-compile] [--profile] [--iteration-frames 2000]
        [--no-collection] [--no-maigdt] [--tiny]

The compiled setting that ``madac_compiled_over_plain`` reports (:data:`COMPILED`) is timed by
default (its first updates take about a minute of compilation); ``--compile`` adds every other
``compile_scope`` and plain PyTorch with its SAC step under ``torch.compile`` (minutes each),
``--no-compile`` leaves compilation out. ``--tiny`` runs every part but compilation at toy sizes
in seconds (a smoke test, not a benchmark).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.discriminator import absorbing_transitions
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.madac import MADAC, MADACConfig
from fisher_rl.envs.observation import observation_size
from fisher_rl.train import ExperimentConfig

LOW, HIGH = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])

#: the SAC learner's speed settings (``SACConfig`` fields), each timed against the defaults
EAGER_VARIANTS = {
    "deactivate_vmap": {"deactivate_vmap": True},
    "group_optimizers": {"group_optimizers": True},
}
COMPILE_VARIANTS = {
    "compile_optimizer": {"compile": True, "compile_scope": "optimizer"},
    "compile_step": {"compile": True, "compile_scope": "step"},
    "compile_update": {"compile": True, "compile_scope": "update"},
}
#: the compiled setting that ``madac_compiled_over_plain`` (and the compiled iteration) reports
COMPILED = {"compile": True, "compile_scope": "optimizer", "group_optimizers": True}


def _batch(b, n, obs):
    td = TensorDict(
        {
            OBS_KEY: torch.randn(b, n, obs),
            ACTION_KEY: LOW + (HIGH - LOW) * torch.rand(b, n, 2),
            "next": {
                "agents": {"observation": torch.randn(b, n, obs), "reward": torch.randn(b, n, 1)},
                "done": torch.zeros(b, 1, dtype=torch.bool),
                "terminated": torch.zeros(b, 1, dtype=torch.bool),
                "truncated": torch.zeros(b, 1, dtype=torch.bool),
            },
        },
        [b],
    )
    return absorbing_transitions(td, (LOW + HIGH) / 2)


def _mlp(i, o, h, depth=2, act=nn.ReLU, sn=False):
    layers, d = [], i
    for _ in range(depth):
        lin = nn.Linear(d, h)
        layers += [spectral_norm(lin) if sn else lin, act()]
        d = h
    out = nn.Linear(d, o)
    return nn.Sequential(*layers, spectral_norm(out) if sn else out)


def _frozen(net: nn.Sequential, x):
    """``net(x)`` with its weights detached: the gradient reaches ``x`` only."""
    for layer in net:
        if isinstance(layer, nn.Linear):
            x = F.linear(x, layer.weight.detach(), layer.bias.detach())
        else:
            x = layer(x)
    return x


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
        logp = torch.distributions.Normal(loc, scale).log_prob(u) - torch.log(
            self.half * (1 - a.pow(2)) + 1e-6
        )
        return self.mid + self.half * a, logp.sum(-1).sum(-1, keepdim=True)

    def _x(self, obs, ab, act):
        return torch.cat((obs * 0.05, ab, (act - self.mid) / self.half), -1).flatten(-2)

    def disc_step(self, b, e):
        """One discriminator step (BCE + GP on interpolates); returns the policy reward of ``b``."""
        xe = self._x(e[OBS_KEY], e["agents", "absorbing"], e[ACTION_KEY])
        xp = self._x(b[OBS_KEY], b["agents", "absorbing"], b[ACTION_KEY])
        le, lp = self.disc(xe), self.disc(xp)
        bce = 0.5 * (
            F.binary_cross_entropy_with_logits(le, torch.ones_like(le))
            + F.binary_cross_entropy_with_logits(lp, torch.zeros_like(lp))
        )
        al = torch.rand(xe.shape[0], 1)
        xi = (al * xe + (1 - al) * xp).requires_grad_(True)
        (g,) = torch.autograd.grad(self.disc(xi).sum(), xi, create_graph=True)
        loss_d = bce + (g.norm(dim=-1) - 1).pow(2).mean()
        self.opt_d.zero_grad()
        loss_d.backward()
        self.opt_d.step()
        with torch.no_grad():
            return self.disc(xp)

    def sac_step(self, b, r):
        """One SAC step (critics, actor, alpha, soft target update) on ``b`` with rewards ``r``."""
        obs, ab, act = b[OBS_KEY], b["agents", "absorbing"], b[ACTION_KEY]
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
        qa = torch.min(_frozen(self.q[0], xa), _frozen(self.q[1], xa))  # as SACLoss: Q not trained
        loss_a = (alpha * logp - qa).mean()
        loss_al = -(self.log_alpha * (logp.detach() - 2.0 * self.n)).mean()
        self.opt_a.zero_grad()
        self.opt_q.zero_grad()
        self.opt_al.zero_grad()
        (loss_q + loss_a + loss_al).backward()
        if self.grad_clip > 0:  # as MultiAgentSAC.sac_update (SACConfig.grad_clip, default 10)
            nn.utils.clip_grad_norm_(self.q.parameters(), self.grad_clip)
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.grad_clip)
        self.opt_a.step()
        self.opt_q.step()
        self.opt_al.step()
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                pt.lerp_(p, self.tau)

    def update(self, b, e):
        self.sac_step(b, self.disc_step(b, e))


class _Buffer:
    """A stand-in for the expert buffer: always the same batch."""

    def __init__(self, batch):
        self.batch = batch

    def sample(self):
        return self.batch


def _time(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def _madac(agents, hidden, batch, expert, spectral_norm=False, **settings) -> MADAC:
    """MADAC with ``settings`` whose expert batch is always ``expert``."""
    cfg = MADACConfig(
        hidden=hidden, disc_hidden=hidden, use_spectral_norm=spectral_norm, **settings
    )
    m = MADAC(
        cfg,
        AgentSpecs(agents, observation_size(agents, 2), LOW, HIGH),
        ExperimentConfig(batch_size=batch, progress=False),
    )
    m.expert = _Buffer(expert)
    return m


def parity(settings: dict, agents: int, hidden: int, batch: int, updates: int) -> dict:
    """MADAC with ``settings`` and with the defaults, from the same seed on the same batches: the
    largest differences of the logged losses (relative) and of the parameters after ``updates``."""
    obs = observation_size(agents, 2)
    torch.manual_seed(0)
    pol, exp = _batch(batch, agents, obs), _batch(batch, agents, obs)
    runs = []
    for s in ({}, settings):
        torch.manual_seed(1)
        m = _madac(agents, hidden, batch, exp, **s)
        losses = [{k: float(v) for k, v in m.update(pol.clone()).items()} for _ in range(updates)]
        runs.append((losses, [q.detach().clone() for q in m.parameters()]))
    (la, pa), (lb, pb) = runs
    rel = max(
        abs(a[k] - b[k]) / max(abs(a[k]), 1e-6) for a, b in zip(la, lb, strict=True) for k in a
    )
    par = max(float((a - b).abs().max()) for a, b in zip(pa, pb, strict=True))
    return {"updates": updates, "max_rel_loss_diff": rel, "max_param_diff": par}


def aten_ms(fn, n: int = 5) -> tuple[float, float]:
    """``(wall, time in ATen operators)`` per call of ``fn``, in ms (torch.profiler, CPU)."""
    from torch.profiler import ProfilerActivity, profile

    fn()
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(n):
            fn()
    wall = (time.perf_counter() - t0) / n
    aten = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key.startswith("aten::"))
    return 1e3 * wall, aten / n / 1e3


def python_shares(fn, n: int = 10) -> dict[str, float]:
    """Where ``n`` calls of ``fn`` spend their time (cProfile, own time per function), as shares:
    torch's C++ (operators, the autograd engine), and the Python of tensordict, torchrl, torch
    and everything else."""
    import cProfile
    import pstats

    fn()
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(n):
        fn()
    prof.disable()
    shares: dict[str, float] = {}
    for (path, _, name), (_, _, own, _, _) in pstats.Stats(prof).stats.items():
        if path == "~":
            part = "torch_cpp" if "torch" in name else "python_builtins"
        else:
            part = next(
                (
                    lib
                    for lib in ("tensordict", "torchrl", "fisher_rl", "torch")
                    if f"/{lib}/" in path
                ),
                "other_python",
            )
        shares[part] = shares.get(part, 0.0) + own
    total = sum(shares.values())
    return {k: v / total for k, v in sorted(shares.items(), key=lambda kv: -kv[1])}


def _scenario4_env(num_envs: int, agents: int):
    from fisher_rl.envs.scenarios import build_scenario
    from fisher_rl.envs.tracking import TrackingEnv

    return TrackingEnv(
        build_scenario("4", agents, 0.08), n_agents=agents, num_envs=num_envs, seed=0
    )


def collection_rates(agents: int, hidden: int, num_envs=(1, 8, 16), frames: int = 3200) -> dict:
    """Env frames/s of MADAC's collection (TorchRL ``Collector``, stochastic actor, the trainer's
    ``StepCounter`` + ``RewardSum``) at each ``num_envs``."""
    from torchrl.collectors import Collector

    from fisher_rl.train import training_env

    out = {}
    for n in num_envs:
        env = _scenario4_env(n, agents)
        madac = MADAC(MADACConfig(hidden=hidden, disc_hidden=hidden), AgentSpecs.of_env(env))
        fpb = 16 * n * max(1, 200 // (16 * n))  # ~200 frames per batch, a multiple of num_envs
        col = Collector(
            training_env(env),
            madac.actor,
            frames_per_batch=fpb,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
        it = iter(col)
        next(it)  # warm-up
        t0, got = time.perf_counter(), 0
        while got < frames:
            got += next(it).numel()
        out[n] = got / (time.perf_counter() - t0)
        col.shutdown()
    return out


_STEP_KEYS = (
    OBS_KEY,
    ACTION_KEY,
    ("next", *OBS_KEY),
    ("next", "agents", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


def _plain_iteration(
    env, agents: int, hidden: int, frames: int, utd: float, batch: int, warmup: int
) -> float:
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
        storage[n_stored : n_stored + flat.shape[0]] = flat
        n_stored += flat.shape[0]
        done_frames += flat.shape[0]
        if done_frames >= warmup:
            debt += utd * flat.shape[0]
            while debt >= 1:
                debt -= 1
                idx = torch.randint(n_stored, (batch,))
                plain.update(storage[idx], exp[torch.randint(exp.shape[0], (batch,))])
    return time.perf_counter() - t0


def _train(agents, hidden, frames, num_envs, utd, batch, settings) -> float:
    from fisher_rl.train import fit

    env = _scenario4_env(num_envs, agents)
    expert = _batch(4096, agents, env.obs_dim)
    fpb = num_envs * max(1, min(200, frames // 2) // num_envs)
    experiment = ExperimentConfig(
        batch_size=batch,
        utd=utd,
        warmup_steps=min(1000, frames // 4),
        frames_per_batch=fpb,
        total_frames=frames,
        episodes=10**6,
        checkpoint_interval=0,
        progress=False,
        logger="none",
        num_threads=torch.get_num_threads(),
    )
    algo = MADACConfig(hidden=hidden, disc_hidden=hidden, **settings)
    t0 = time.perf_counter()
    fit(algo, experiment, env, experts=expert, seed=0)
    return time.perf_counter() - t0


def iteration_ratio(
    agents: int,
    hidden: int,
    frames: int,
    num_envs: int = 8,
    utd: float = 0.25,
    batch: int = 256,
    settings: dict | None = None,
    repeats: int = 2,
) -> dict:
    """Wall-clock of ``frames`` env frames of MADAC training (collect + update at ``utd``) on the
    project's Trainer with ``settings``, against :func:`_plain_iteration`; both per 10,000
    frames, summed over ``repeats`` runs of each in the order A B B A ... (a load that drifts
    over the runs slows both alike). Compiled settings get one short warm-up run first
    (compilation caches filled; each timed run still traces its own new agent)."""
    settings = settings or {}
    if settings.get("compile"):
        _train(agents, hidden, max(64, num_envs * 8), num_envs, 1.0, batch, settings)
    ours = plain = 0.0
    for r in range(repeats):
        for side in ("ours", "plain") if r % 2 == 0 else ("plain", "ours"):
            if side == "ours":
                ours += _train(agents, hidden, frames, num_envs, utd, batch, settings)
            else:
                plain += _plain_iteration(
                    _scenario4_env(num_envs, agents),
                    agents,
                    hidden,
                    frames,
                    utd,
                    batch,
                    min(1000, frames // 4),
                )
    scale = 10_000 / frames / repeats
    return {
        "ours_s_per_10k": ours * scale,
        "plain_s_per_10k": plain * scale,
        "over_plain": plain / ours,
    }


def _settings_text(settings: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in settings.items())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--rounds", type=int, default=21)
    p.add_argument("--updates", type=int, default=6, help="updates per run and round")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--spectral-norm", action="store_true", help="spectral norm in both discriminators"
    )
    p.add_argument(
        "--no-maigdt", action="store_true", help="skip MAIGDT's sequences/s and inference time"
    )
    p.add_argument(
        "--compile",
        action="store_true",
        help="also time every compile_scope, and plain PyTorch's SAC step compiled",
    )
    p.add_argument("--no-compile", action="store_true", help="no compiled setting at all")
    p.add_argument("--profile", action="store_true", help="ATen time per update, MADAC and plain")
    p.add_argument(
        "--parity-updates",
        type=int,
        default=20,
        help="updates of each fast setting's agreement check (0: skip)",
    )
    p.add_argument(
        "--iteration-frames",
        type=int,
        default=2000,
        help="env frames of the training-iteration timing (0: skip)",
    )
    p.add_argument(
        "--iteration-repeats",
        type=int,
        default=2,
        help="runs of each side of the training-iteration timing (A B B A ...)",
    )
    p.add_argument("--no-collection", action="store_true", help="skip the collection frames/s")
    p.add_argument("--tiny", action="store_true", help="toy sizes: a smoke test in seconds")
    a = p.parse_args()
    collect_envs, collect_frames, iter_envs, maigdt_kw = (1, 8, 16), 3200, 8, {}
    if a.tiny:
        a.batch, a.hidden, a.rounds, a.updates, a.parity_updates = 16, 16, 1, 2, 2
        a.compile, a.no_compile = False, True
        a.iteration_frames, a.iteration_repeats = min(a.iteration_frames, 96), 1
        collect_envs, collect_frames, iter_envs = (1, 2), 32, 2
        from fisher_rl.algos.maigdt import MAIGDTConfig

        maigdt_kw = {
            "cfg": MAIGDTConfig(embed=16, phi_embed=8, context=4),
            "batch": 4,
            "updates": 2,
            "envs": (1, 2),
            "steps": 2,
        }
    torch.set_num_threads(a.threads)
    obs = observation_size(a.agents, 2)
    torch.manual_seed(0)
    pol, exp = _batch(a.batch, a.agents, obs), _batch(a.batch, a.agents, obs)
    plain = PlainMADAC(a.agents, obs, a.hidden, sn=a.spectral_norm)
    plain_r = torch.randn(a.batch, 1)

    variants = {"defaults": {}, **EAGER_VARIANTS}
    if a.compile:
        variants.update(COMPILE_VARIANTS)
    if not a.no_compile:
        variants["compiled"] = COMPILED
    agents = {
        name: _madac(a.agents, a.hidden, a.batch, exp, a.spectral_norm, **s)
        for name, s in variants.items()
    }
    sac_only = _madac(a.agents, a.hidden, a.batch, exp, a.spectral_norm)
    runs = {f"MADAC, {name}": (lambda m=m: m.update(pol.clone())) for name, m in agents.items()}
    runs.update(
        {
            "MADAC discriminator step only": lambda: sac_only.update_discriminator(pol, exp),
            "MADAC SAC step only (SACLoss)": lambda: sac_only.update_policy(pol.clone()),
            "plain PyTorch SAC + discriminator": lambda: plain.update(pol, exp),
            "plain discriminator step only": lambda: plain.disc_step(pol, exp),
            "plain SAC step only": lambda: plain.sac_step(pol, plain_r),
        }
    )
    if a.compile:  # the SAC step compiled; the discriminator's double backward stays eager
        plain_c = PlainMADAC(a.agents, obs, a.hidden, sn=a.spectral_norm)
        plain_sac = torch.compile(plain_c.sac_step)
        runs["plain PyTorch, SAC step compiled"] = lambda: plain_sac(
            pol, plain_c.disc_step(pol, exp)
        )
    first = {}
    for k, fn in runs.items():  # warm-up (and compilation)
        t0 = time.perf_counter()
        _time(fn, 3)
        first[k] = time.perf_counter() - t0
    rates = {k: [] for k in runs}
    for _ in range(a.rounds):
        for k, fn in runs.items():
            rates[k].append(_time(fn, a.updates))
    med = {k: statistics.median(v) for k, v in rates.items()}

    def ratio(k: str, ref: str) -> float:
        """The median over rounds of ``k``'s rate over ``ref``'s in the same round."""
        return statistics.median(x / y for x, y in zip(rates[k], rates[ref], strict=True))

    base, eager = "plain PyTorch SAC + discriminator", "MADAC, defaults"
    print(
        f"N={a.agents} batch={a.batch} hidden={a.hidden} threads={a.threads} "
        f"spectral_norm={a.spectral_norm}, {a.rounds} interleaved rounds of {a.updates} updates; "
        "medians of the rates and of the ratios within a round"
    )
    for k, v in med.items():
        print(
            f"  {k:<42} {v:7.1f} updates/s   {ratio(k, base):5.2f}x plain   "
            f"{ratio(k, eager):5.2f}x defaults"
            + (f"   (first 3: {first[k]:.0f} s)" if first[k] > 5 else "")
        )
    for name, s in variants.items():
        if s:
            print(f"  {name}: {_settings_text(s)}")
    ratios = {
        "madac_eager_over_plain": ratio(eager, base),
        "disc_step_over_plain": ratio(
            "MADAC discriminator step only", "plain discriminator step only"
        ),
        "sac_step_over_plain": ratio("MADAC SAC step only (SACLoss)", "plain SAC step only"),
    }
    for name in variants:
        if name != "defaults":
            ratios[f"madac_{name}_over_plain"] = ratio(f"MADAC, {name}", base)
            ratios[f"{name}_bought"] = ratio(f"MADAC, {name}", eager)  # over the defaults
    if a.compile:
        ratios["plain_compiled_over_plain"] = ratio("plain PyTorch, SAC step compiled", base)
    if a.parity_updates:
        checks = {**EAGER_VARIANTS, **({} if a.no_compile else {"compiled": COMPILED})}
        for name, s in checks.items():
            par = parity(s, a.agents, a.hidden, a.batch, a.parity_updates)
            print(
                f"  {name} vs defaults over {par['updates']} updates (same seed): losses within "
                f"{par['max_rel_loss_diff']:.1e} (relative), parameters within "
                f"{par['max_param_diff']:.1e}"
            )
            ratios[f"{name}_parity_max_rel_loss_diff"] = par["max_rel_loss_diff"]
    if a.profile:
        ours_wall, ours_aten = aten_ms(lambda: agents["defaults"].update(pol.clone()))
        plain_wall, plain_aten = aten_ms(lambda: plain.update(pol, exp))
        print(
            f"  profile (one update, torch.profiler): MADAC {ours_wall:.1f} ms, "
            f"{ours_aten:.1f} ms in ATen ops; plain {plain_wall:.1f} ms, {plain_aten:.1f} ms"
        )
        ratios.update(
            profile_madac_aten_ms=ours_aten,
            profile_madac_wall_ms=ours_wall,
            profile_plain_aten_ms=plain_aten,
            profile_plain_wall_ms=plain_wall,
        )
        for name, fn in (
            ("madac", lambda: agents["defaults"].update(pol.clone())),
            ("plain", lambda: plain.update(pol, exp)),
        ):
            shares = python_shares(fn)
            print(
                f"  cProfile, {name} update, own time: "
                + ", ".join(f"{k} {v:.0%}" for k, v in shares.items())
            )
            ratios.update({f"profile_{name}_share_{k}": v for k, v in shares.items()})
    if not a.no_collection:
        rates = collection_rates(a.agents, a.hidden, collect_envs, collect_frames)
        for n, r in rates.items():
            print(f"  collection, scenario 4, num_envs={n:<3} {r:8.0f} env frames/s")
            ratios[f"collect_frames_per_s_envs{n}"] = r
    if a.iteration_frames:
        iters = {"iteration": {}, **({} if a.no_compile else {"iteration_compiled": COMPILED})}
        for key, s in iters.items():
            it = iteration_ratio(
                a.agents,
                a.hidden,
                a.iteration_frames,
                iter_envs,
                batch=a.batch,
                settings=s,
                repeats=a.iteration_repeats,
            )
            print(
                f"  training iteration ({_settings_text(s) or 'defaults'}; num_envs {iter_envs}, "
                f"utd 0.25, scenario 4): ours {it['ours_s_per_10k']:.0f} s, plain "
                f"{it['plain_s_per_10k']:.0f} s per 10,000 frames "
                f"({it['over_plain']:.2f}x plain)"
            )
            ratios[f"{key}_over_plain"] = it["over_plain"]
    if not a.no_maigdt:
        sys.path.insert(0, str(Path(__file__).parent))
        from maigdt_throughput import maigdt_throughput

        m = maigdt_throughput(n_agents=a.agents, threads=a.threads, **maigdt_kw)
        steps = ", ".join(f"{e} env(s) {ms:.1f} ms" for e, ms in m["step_ms"].items())
        print(
            f"MAIGDT (N={a.agents}): {m['sequences_per_s']:.0f} training sequences/s "
            f"({m['update_ms']:.0f} ms per update); policy per env step: {steps}"
        )
        ratios["maigdt_sequences_per_s"] = m["sequences_per_s"]
    print(json.dumps({k: float(f"{v:.4g}") for k, v in ratios.items()}))


if __name__ == "__main__":
    main()
