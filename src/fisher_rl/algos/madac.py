"""MADAC: multi-agent Discriminator-Actor-Critic (FISHER stage 1, REFERENCE §4).

DAC (Kostrikov et al. 2019) with SAC instead of TD3, CTDE for N AUVs:

* per-AUV tanh-Gaussian actors (``common.make_actor``), executed on each AUV's own observation;
* centralised twin Q critics over all AUVs' observations, absorbing flags and actions
  (``common.make_critic``), trained with TorchRL's ``SACLoss``;
* a discriminator (``discriminator.Discriminator``) trained on replay-buffer samples against
  expert (s, a) pairs, with gradient penalty and spectral norm; centralised (MADAC: one score
  for every AUV) or decentralised (MAIDAC: one D per AUV);
* the SAC reward of every sampled transition is relabelled with the current discriminator,
  ``log D - log(1 - D)``; the env reward is never used for learning, only logged per AUV
  (and expert-normalised with the dataset's constants) as the indicator;
* DAC's absorbing state for terminated episodes (``discriminator.absorbing_transitions``).

:func:`train_madac` is the loop: a TorchRL ``Collector`` on the ``TrackingEnv``, one
discriminator and ``utd`` SAC updates per collected frame (frame = one joint step of one env).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import Collector

from ..data import load_transitions
from ..eval.evaluate import evaluate_policy
from ..utils.io import atomic_write_text, json_safe
from .common import (
    OBS_KEY,
    REWARD_KEY,
    EpisodeLogger,
    load_checkpoint,
    make_actor,
    make_critic,
    make_replay_buffer,
    make_sac_loss,
    save_checkpoint,
)
from .discriminator import (
    DISCRIMINATOR_MODES,
    Discriminator,
    absorbing_transitions,
    discriminator_loss,
)

__all__ = ["MADACConfig", "MADAC", "train_madac", "select_expert_episodes", "evaluate_policy"]


@dataclass
class MADACConfig:
    """Hyperparameters of MADAC / MAIDAC (defaults: REFERENCE §1 and §6)."""

    discriminator: str = "centralized"  # centralized (MADAC) | decentralized (MAIDAC)
    lr: float = 3e-4  # actor, critics, alpha
    lr_discriminator: float | None = None  # default: lr
    hidden: int = 256  # actor and critic width
    depth: int = 2  # hidden layers of actor and critic
    disc_hidden: int = 256  # discriminator width (2 tanh layers)
    disc_depth: int = 2
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005  # SoftUpdate of the target critics
    alpha_init: float = 1.0
    gp_weight: float = 1.0  # gradient-penalty factor (paper: 1.0)
    use_spectral_norm: bool = True
    utd: float = 1.0  # SAC updates per collected frame
    disc_updates: int = 1  # discriminator updates per SAC update
    warmup_steps: int = 1000  # uniform-random frames before learning starts
    frames_per_batch: int = 200  # frames collected between update phases (all envs together)
    buffer_size: int = 1_000_000
    episodes: int = 200  # training episodes (all envs together)
    total_frames: int | None = None  # an extra cap on collected frames (smoke runs)
    eval_interval: int = 10  # episodes between deterministic evaluations (0: none)
    eval_episodes: int = 1
    checkpoint_interval: int = 50  # episodes between checkpoints (0: only the final one)
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    # None: one joint Q shared by all AUVs when the discriminator is centralised (every AUV gets
    # the same reward), one centralised Q head per AUV when it is decentralised
    share_critic_params: bool | None = None
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0
    num_threads: int = 1
    logger: str = "csv"  # csv | tensorboard | none
    progress: bool = True  # tqdm bar

    def __post_init__(self) -> None:
        if self.discriminator not in DISCRIMINATOR_MODES:
            raise ValueError(f"unknown discriminator {self.discriminator!r}; expected one of {DISCRIMINATOR_MODES}")
        for name in ("lr", "hidden", "batch_size", "frames_per_batch", "buffer_size", "episodes", "disc_hidden"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("utd", "disc_updates", "warmup_steps", "gp_weight", "eval_interval", "checkpoint_interval"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if self.total_frames is not None and self.total_frames < 1:
            raise ValueError(f"total_frames must be >= 1 or null, got {self.total_frames}")


def _as_config(cfg) -> MADACConfig:
    if isinstance(cfg, MADACConfig):
        return cfg
    from omegaconf import OmegaConf

    return MADACConfig(**OmegaConf.to_container(cfg, resolve=True)) if not isinstance(cfg, dict) \
        else MADACConfig(**cfg)


class MADAC(nn.Module):
    """Networks, losses and optimisers of MADAC, and its two update steps."""

    def __init__(self, cfg: MADACConfig, obs_dim: int, n_agents: int, low, high, device="cpu"):
        super().__init__()
        self.cfg = cfg
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        kw = {"hidden": cfg.hidden, "depth": cfg.depth, "obs_scale": cfg.obs_scale, "device": device}
        self.actor = make_actor(obs_dim, n_agents, low, high, share_params=cfg.share_actor_params, **kw)
        share_q = cfg.share_critic_params
        if share_q is None:
            share_q = cfg.discriminator == "centralized"
        self.critic = make_critic(obs_dim, n_agents, low, high, share_params=share_q, **kw)
        self.loss, self.target_updater = make_sac_loss(self.actor, self.critic, cfg)
        self.disc = Discriminator(obs_dim, n_agents, low, high, mode=cfg.discriminator, hidden=cfg.disc_hidden,
                                  depth=cfg.disc_depth, obs_scale=cfg.obs_scale,
                                  use_spectral_norm=cfg.use_spectral_norm, device=device)
        self.register_buffer("absorbing_action", ((low + high) / 2.0).to(device))
        self.actor_params = [p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad]
        self.critic_params = [p for p in self.loss.qvalue_network_params.values(True, True) if p.requires_grad]
        self.optimizers = {
            "opt_actor": torch.optim.Adam(self.actor_params, lr=cfg.lr),
            "opt_critic": torch.optim.Adam(self.critic_params, lr=cfg.lr),
            "opt_alpha": torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr),
            "opt_discriminator": torch.optim.Adam(self.disc.parameters(), lr=cfg.lr_discriminator or cfg.lr),
        }

    def checkpoint_modules(self) -> dict:
        """What a checkpoint stores (``loss`` holds actor, critics, targets and log alpha)."""
        return {"loss": self.loss, "discriminator": self.disc, **self.optimizers}

    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        """Flat env transitions -> training transitions (absorbing states, agent-level flags)."""
        return absorbing_transitions(td.reshape(-1), self.absorbing_action)

    def update_discriminator(self, policy: TensorDictBase, expert: TensorDictBase) -> dict[str, float]:
        out = discriminator_loss(self.disc, expert, policy, self.cfg.gp_weight)
        opt = self.optimizers["opt_discriminator"]
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()
        return {f"disc_{k}": float(v.detach()) for k, v in out.items()}

    def update_policy(self, batch: TensorDictBase) -> dict[str, float]:
        """One SAC step on ``batch`` with its rewards relabelled by the discriminator."""
        batch.set(("next", *REWARD_KEY), self.disc.reward(batch))
        out = self.loss(batch)
        opts = [self.optimizers[k] for k in ("opt_actor", "opt_critic", "opt_alpha")]
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        (out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]).backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
            nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        for opt in opts:
            opt.step()
        self.target_updater.step()
        return {k: float(out[k].detach()) for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy")}


def select_expert_episodes(td: TensorDictBase, n: int) -> TensorDictBase:
    """The steps of the first ``n`` episodes (by id) of a flat TED dataset."""
    ep = td.get("episode").reshape(-1)
    ids = torch.unique(ep)
    if n > len(ids):
        raise ValueError(f"{n} expert episodes requested but the dataset holds {len(ids)}")
    return td[torch.isin(ep, ids[:n])]


def train_madac(cfg, env, expert_td: TensorDictBase, *, seed: int = 0, out_dir=None, n_experts: int | None = None,
                normalise: Callable | None = None, eval_env=None, logger=None, resume=None) -> tuple[MADAC, dict]:
    """Train MADAC on ``env`` (a ``TrackingEnv``) from expert transitions ``expert_td``.

    ``normalise(ret)`` maps a mean-over-AUVs env return to its expert-normalised value;
    ``out_dir`` receives ``checkpoint.pt`` (periodic and final); ``resume`` a checkpoint path
    to continue from (networks, optimisers, buffer, counters, RNG; the episodes in flight
    restart from a reset). Returns the trained :class:`MADAC` and a metrics dict.
    """
    cfg = _as_config(cfg)
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(seed)
    t_start = time.perf_counter()
    n_agents, obs_dim = env.n_agents, env.obs_dim
    if cfg.frames_per_batch % env.num_envs:
        raise ValueError(f"frames_per_batch ({cfg.frames_per_batch}) must be a multiple of num_envs ({env.num_envs})")
    if n_experts is not None:
        expert_td = select_expert_episodes(expert_td, n_experts)
    e_obs = expert_td.get(OBS_KEY)
    if tuple(e_obs.shape[1:]) != (n_agents, obs_dim):
        raise ValueError(f"expert observations have shape {list(e_obs.shape[1:])} per step, the env's are "
                         f"{[n_agents, obs_dim]}: the expert file is for another N or observation layout")
    agent = MADAC(cfg, obs_dim, n_agents, env._act_low, env._act_high, device=env.device)
    expert_rb = load_transitions(agent.transitions(expert_td), batch_size=cfg.batch_size, device=env.device)
    buffer = make_replay_buffer(cfg.buffer_size, cfg.batch_size, env.device)
    out_dir = Path(out_dir) if out_dir is not None else None
    counters = {"frames": 0, "updates": 0, "episodes": 0, "next_eval": cfg.eval_interval,
                "next_checkpoint": cfg.checkpoint_interval, "update_debt": 0.0}
    if resume is not None:
        state = load_checkpoint(resume, agent.checkpoint_modules(), buffer, env=env)
        counters.update(state["counters"])
    # warm-up rounds up to whole batches; none again after a resume past it
    warmup = 0 if counters["frames"] >= cfg.warmup_steps else \
        int(math.ceil((cfg.warmup_steps - counters["frames"]) / cfg.frames_per_batch)) * cfg.frames_per_batch
    learn_from = counters["frames"] + warmup  # absolute frame count at which updates start
    collector = Collector(env, agent.actor, frames_per_batch=cfg.frames_per_batch, total_frames=-1,
                          init_random_frames=warmup or None, auto_register_policy_transforms=False)
    frame_cap = cfg.total_frames if cfg.total_frames is not None else math.inf
    ep_log = EpisodeLogger(env.num_envs, n_agents, logger=logger, normalise=normalise, progress=cfg.progress,
                           total=int(min(frame_cap, cfg.episodes * env.max_steps)))
    ep_log.episodes = counters["episodes"]
    history: dict[str, list] = {"episodes": ep_log.rows, "evaluations": []}
    last: dict[str, float] = {}
    update_time = 0.0
    updates_at_start = counters["updates"]

    def checkpoint(name="checkpoint.pt"):
        if out_dir is not None:
            save_checkpoint(out_dir / name, agent.checkpoint_modules(), buffer, counters, env=env,
                            extra={"config": asdict(cfg), "seed": seed})

    try:
        for data in collector:
            counters["frames"] += data.numel()
            flat = data.reshape(-1)
            with torch.no_grad():
                d_rew = agent.disc.reward(flat).view(*data.shape, n_agents)
            ep_log.update({"env_return": data.get(("next", *REWARD_KEY)).squeeze(-1), "disc_return": d_rew},
                          data.get(("next", "done")).squeeze(-1), counters["frames"])
            counters["episodes"] = ep_log.episodes
            buffer.extend(agent.transitions(flat))
            if counters["frames"] >= learn_from:
                counters["update_debt"] += cfg.utd * data.numel()
                n_up = int(counters["update_debt"])
                counters["update_debt"] -= n_up
                t0 = time.perf_counter()
                for _ in range(n_up):
                    batch = buffer.sample()
                    for _ in range(cfg.disc_updates):
                        last.update(agent.update_discriminator(batch, expert_rb.sample()))
                    last.update(agent.update_policy(batch))
                    counters["updates"] += 1
                update_time += time.perf_counter() - t0
                if n_up:
                    ep_log.log(last, counters["frames"], prefix="train/")
            if eval_env is not None and cfg.eval_interval and counters["episodes"] >= counters["next_eval"]:
                while counters["next_eval"] <= counters["episodes"]:
                    counters["next_eval"] += cfg.eval_interval
                ev = evaluate_policy(agent.actor, eval_env, normalise)
                history["evaluations"].append({"frames": counters["frames"], "episodes": counters["episodes"], **ev})
                ep_log.log(ev, counters["frames"], prefix="eval/")
            if cfg.checkpoint_interval and counters["episodes"] >= counters["next_checkpoint"]:
                while counters["next_checkpoint"] <= counters["episodes"]:
                    counters["next_checkpoint"] += cfg.checkpoint_interval
                checkpoint()
            post = {"ep": counters["episodes"]}
            for key, short in (("normalised_return", "norm_ret"), ("env_return", "ret")):
                v = ep_log.recent(key)
                if v is not None:
                    post[short] = f"{v:.2f}"
            if "disc_accuracy" in last:
                post["d_acc"] = f"{last['disc_accuracy']:.2f}"
            ep_log.advance(data.numel(), post)
            if counters["episodes"] >= cfg.episodes or counters["frames"] >= frame_cap:
                break
    finally:
        collector.shutdown()
        ep_log.close()
    checkpoint()
    n_upd = counters["updates"] - updates_at_start
    metrics = {
        "frames": counters["frames"], "updates": counters["updates"], "episodes": counters["episodes"],
        "wall_s": time.perf_counter() - t_start, "update_s": update_time,
        "updates_per_s": n_upd / update_time if update_time > 0 else None,
        "last": last, "history": history,
    }
    if out_dir is not None:
        atomic_write_text(out_dir / "metrics.json", json.dumps(json_safe(metrics), indent=2))
    return agent, metrics
