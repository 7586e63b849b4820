"""Multi-agent SAC with CTDE and the off-policy training loop MADAC and MASAC share.

* :class:`SACConfig`: the hyperparameters of the SAC learner and of the collect/update loop.
* :class:`MultiAgentSAC`: per-AUV actors, centralised twin critics, TorchRL ``SACLoss`` +
  ``SoftUpdate`` and their optimisers; :meth:`MultiAgentSAC.sac_update` is one gradient step on
  a batch whose ``("next", "agents", "reward")`` is already what the algorithm learns from.
* :func:`train_off_policy`: a TorchRL ``Collector`` on the ``TrackingEnv``; every batch is
  logged per episode (env reward of every AUV, expert-normalised), stored in the replay buffer
  and followed by ``utd`` x frames updates of the agent; deterministic evaluations, periodic
  checkpoints (networks, optimisers, buffer, counters, history, RNG) and exact resume.

An algorithm plugs in by subclassing :class:`MultiAgentSAC` and defining ``ALGO`` (its name in
checkpoints), :meth:`~MultiAgentSAC.transitions` (env batch -> buffer rows),
:meth:`~MultiAgentSAC.update` (one update from a buffer batch) and optionally
:meth:`~MultiAgentSAC.step_signals` (extra per-step, per-AUV values to log).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.collectors import Collector

from ..budget import Budget, new_part_id
from ..eval.validation import Validation, check_select
from ..utils.io import atomic_write_text, json_safe
from .common import (
    REWARD_KEY,
    EpisodeLogger,
    check_finite,
    due,
    load_checkpoint,
    make_actor,
    make_critic,
    make_replay_buffer,
    make_sac_loss,
    progress_postfix,
    save_checkpoint,
    validate_and_log,
)
from .registry import check_provenance, checkpoint_provenance, read_checkpoint, save_policy_file

__all__ = ["SACConfig", "MultiAgentSAC", "train_off_policy"]


@dataclass
class SACConfig:
    """SAC learner and off-policy loop (defaults: REFERENCE §1 and §6)."""

    lr: float = 3e-4  # actor, critics, alpha
    hidden: int = 256  # actor and critic width
    depth: int = 2  # hidden layers of actor and critic
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005  # SoftUpdate of the target critics
    alpha_init: float = 0.1  # every run in docs/results.md used 0.1 (SAC's usual 1.0 is large next to rewards ~ 0.1-1)
    utd: float = 1.0  # gradient updates per collected frame
    warmup_steps: int = 1000  # uniform-random frames before learning starts
    frames_per_batch: int = 200  # frames collected between update phases (all envs together)
    buffer_size: int = 1_000_000
    episodes: int = 200  # training episodes (all envs together)
    total_frames: int | None = None  # an extra cap on collected frames (smoke runs)
    eval_interval: int = 10  # episodes between validation evaluations (0: none)
    eval_episodes: int | None = None  # validation episodes per evaluation (None: the suite's)
    select: str = "best"  # the policy the run keeps (policy.pt): best on validation | last
    checkpoint_interval: int = 50  # episodes between checkpoints (0: only the final one)
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    share_critic_params: bool | None = None  # None: the algorithm's default
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0
    num_threads: int = 1
    logger: str = "csv"  # csv | tensorboard | none
    progress: bool = True  # tqdm bar

    def __post_init__(self) -> None:
        for name in ("lr", "hidden", "batch_size", "frames_per_batch", "buffer_size", "episodes"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("utd", "warmup_steps", "eval_interval", "checkpoint_interval"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if self.total_frames is not None and self.total_frames < 1:
            raise ValueError(f"total_frames must be >= 1 or null, got {self.total_frames}")
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1 or null (the suite's), got {self.eval_episodes}")
        check_select(self.select)


class MultiAgentSAC(nn.Module):
    """Per-AUV tanh-Gaussian actors + centralised twin critics + ``SACLoss`` (CTDE)."""

    ALGO = "sac"
    #: critic heads when ``cfg.share_critic_params`` is None: False = one centralised Q per AUV
    SHARE_CRITIC_DEFAULT = False

    def __init__(self, cfg: SACConfig, obs_dim: int, n_agents: int, low, high, device="cpu"):
        super().__init__()
        self.cfg = cfg
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        kw = {"hidden": cfg.hidden, "depth": cfg.depth, "obs_scale": cfg.obs_scale, "device": device}
        self.actor = make_actor(obs_dim, n_agents, low, high, share_params=cfg.share_actor_params, **kw)
        share_q = self.SHARE_CRITIC_DEFAULT if cfg.share_critic_params is None else cfg.share_critic_params
        self.critic = make_critic(obs_dim, n_agents, low, high, share_params=share_q, **kw)
        self.loss, self.target_updater = make_sac_loss(self.actor, self.critic, cfg)
        self.register_buffer("absorbing_action", ((low + high) / 2.0).to(device))
        self.actor_params = [p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad]
        self.critic_params = [p for p in self.loss.qvalue_network_params.values(True, True) if p.requires_grad]
        self.optimizers = {
            "opt_actor": torch.optim.Adam(self.actor_params, lr=cfg.lr),
            "opt_critic": torch.optim.Adam(self.critic_params, lr=cfg.lr),
            "opt_alpha": torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr),
        }
        self.n_updates = 0

    # -- what an algorithm defines
    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        """Flat env transitions -> replay-buffer rows."""
        raise NotImplementedError

    def update(self, batch: TensorDictBase, expert: Any = None) -> dict[str, float]:
        """One update from a replay-buffer ``batch`` (``expert``: the expert buffer, if any)."""
        raise NotImplementedError

    def step_signals(self, flat: TensorDictBase) -> dict[str, torch.Tensor]:
        """Extra per-step per-AUV values ``{name: [T, N]}`` summed per episode in the log."""
        return {}

    def pretrain(self, expert: Any = None) -> dict[str, float]:
        """Updates before the first collection (e.g. behaviour cloning); none by default."""
        return {}

    def provenance(self) -> dict:
        """What else the checkpoint records about this agent (e.g. the reward setting)."""
        return {}

    def checkpoint_modules(self) -> dict:
        """What a checkpoint stores (``loss`` holds actor, critics, targets and log alpha)."""
        return {"loss": self.loss, **self.optimizers}

    # -- the shared SAC step
    def sac_update(self, batch: TensorDictBase,
                   extra_actor_loss: Callable[[TensorDictBase], torch.Tensor] | None = None) -> dict[str, float]:
        """One SAC step (critics, actor, alpha) and the target update, on ``batch`` as it is;
        ``extra_actor_loss(sac_out)`` (a scalar of the actor's parameters only, given SACLoss's
        output) joins the actor's loss."""
        self.n_updates += 1
        out = self.loss(batch)
        losses = {k: out[k] for k in ("loss_qvalue", "loss_actor", "loss_alpha")}
        if extra_actor_loss is not None:
            losses["extra actor loss"] = extra_actor_loss(out)
        check_finite(losses, self.n_updates)
        opts = [self.optimizers[k] for k in ("opt_actor", "opt_critic", "opt_alpha")]
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
            nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        for opt in opts:
            opt.step()
        self.target_updater.step()
        return {k: float(out[k].detach()) for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy")}


def train_off_policy(agent: MultiAgentSAC, env, *, expert=None, seed: int = 0, out_dir=None,
                     normalise: Callable | None = None, validation: Validation | None = None, eval_env=None,
                     logger=None, resume=None, extra: dict | None = None, postfix_keys=(),
                     budget_counts: dict | None = None, upstream_budgets=()) -> dict:
    """Collect with ``agent.actor`` on ``env`` and update ``agent`` off-policy.

    Frames are joint steps of one env; after ``warmup_steps`` uniform-random frames every
    collected frame earns ``utd`` updates.  Every ``eval_interval`` episodes and at the end the
    actor runs on ``validation`` (or on a plain ``eval_env``, wrapped as one); the run keeps its
    best (``select="best"``) or last policy as ``policy.pt``.  ``out_dir`` receives
    ``checkpoint.pt`` (every ``checkpoint_interval`` episodes and at the end), a policy-only
    snapshot of each checkpoint (``snapshots/episode<k>.pt``), ``best_policy.pt``, ``policy.pt``
    and ``metrics.json``; ``resume`` is a checkpoint to continue from (refused when written by
    another algorithm or for another scenario / N / observation size).  A resume is exact when
    the checkpoint was taken at a moment when no episode was in flight (one env,
    ``frames_per_batch`` a multiple of the episode length); otherwise the episodes in flight
    restart from a reset.  ``budget_counts`` (expert episodes and frames read) and
    ``upstream_budgets`` go into the run's budget (:mod:`fisher_rl.budget`).
    """
    cfg: SACConfig = agent.cfg
    t_start = time.perf_counter()
    n_agents = env.n_agents
    if cfg.frames_per_batch % env.num_envs:
        raise ValueError(f"frames_per_batch ({cfg.frames_per_batch}) must be a multiple of num_envs ({env.num_envs})")
    if validation is None and eval_env is not None:
        validation = Validation.of_env(eval_env, normalise, cfg.select)
    buffer = make_replay_buffer(cfg.buffer_size, cfg.batch_size, env.device)
    out_dir = Path(out_dir) if out_dir is not None else None
    counters = {"frames": 0, "updates": 0, "episodes": 0, "next_eval": cfg.eval_interval,
                "next_checkpoint": cfg.checkpoint_interval, "update_debt": 0.0, "wall_s": 0.0}
    Validation.init_counters(counters)
    history: dict[str, list] = {"episodes": [], "evaluations": []}
    part_id = new_part_id(agent.ALGO)
    if resume is not None:
        saved_extra = read_checkpoint(resume)["extra"]
        check_provenance(resume, saved_extra, algo=agent.ALGO, env=env)
        state = load_checkpoint(resume, agent.checkpoint_modules(), buffer, env=env)
        counters.update(state["counters"])
        history = state["extra"].get("history", history)
        part_id = saved_extra.get("part_id", part_id)
        agent.n_updates = counters["updates"]
        if validation is not None and out_dir is not None:
            validation.adopt_best(Path(resume).parent, out_dir)
    wall_before = float(counters["wall_s"])
    # warm-up rounds up to whole batches; none again after a resume past it
    warmup = 0 if counters["frames"] >= cfg.warmup_steps else \
        int(math.ceil((cfg.warmup_steps - counters["frames"]) / cfg.frames_per_batch)) * cfg.frames_per_batch
    learn_from = counters["frames"] + warmup  # absolute frame count at which updates start
    collector = Collector(env, agent.actor, frames_per_batch=cfg.frames_per_batch, total_frames=-1,
                          init_random_frames=warmup or None, auto_register_policy_transforms=False)
    frame_cap = cfg.total_frames if cfg.total_frames is not None else math.inf
    ep_log = EpisodeLogger.for_run(env, n_agents, cfg, counters, history, logger=logger, normalise=normalise)
    last: dict[str, float] = {}
    update_time = 0.0
    updates_at_start = counters["updates"]
    provenance = checkpoint_provenance(agent.ALGO, asdict(cfg), env, seed, **agent.provenance(), **(extra or {}),
                                       part_id=part_id)
    if resume is None:  # a resumed run has done its pretraining already (it is in the checkpoint)
        last.update(agent.pretrain(expert))

    def budget() -> dict:
        counters["wall_s"] = wall_before + time.perf_counter() - t_start
        b = Budget.merged(upstream_budgets)
        b.set_part(part_id, agent.ALGO, env_frames=counters["frames"], updates=counters["updates"],
                   wall_s=round(counters["wall_s"], 1), threads=torch.get_num_threads(), **(budget_counts or {}))
        return b.record()

    def save_policy(path, selection):
        save_policy_file(path, {"actor": agent.actor},
                         {**provenance, "selection": selection, "budget": budget(),
                          "validation_curve": validation_curve(history)})

    def checkpoint(name="checkpoint.pt"):
        if out_dir is not None:
            save_checkpoint(out_dir / name, agent.checkpoint_modules(), buffer, counters, env=env,
                            extra={**provenance, "history": history, "budget": budget()})
            # a small policy-only snapshot per checkpoint: the offline dataset rolls these out
            save_policy_file(out_dir / "snapshots" / f"episode{counters['episodes']:05d}.pt", {"actor": agent.actor},
                             {**provenance, "counters": dict(counters), "budget": budget()})

    def validate():
        validate_and_log(validation, {name: agent.actor for name in validation.envs}, counters, history, ep_log,
                         out_dir, save_policy)

    try:
        for data in collector:
            counters["frames"] += data.numel()
            flat = data.reshape(-1)
            signals = {"env_return": data.get(("next", *REWARD_KEY)).squeeze(-1)}
            with torch.no_grad():
                for k, v in agent.step_signals(flat).items():
                    signals[k] = v.reshape(*data.shape, n_agents)
            ep_log.update(signals, data.get(("next", "done")).squeeze(-1), counters["frames"])
            counters["episodes"] = ep_log.episodes
            buffer.extend(agent.transitions(flat))
            if counters["frames"] >= learn_from:
                counters["update_debt"] += cfg.utd * data.numel()
                n_up = int(counters["update_debt"])
                counters["update_debt"] -= n_up
                t0 = time.perf_counter()
                for _ in range(n_up):
                    last.update(agent.update(buffer.sample(), expert))
                    counters["updates"] += 1
                update_time += time.perf_counter() - t0
                if n_up:
                    ep_log.log(last, counters["frames"], prefix="train/")
            if validation is not None and due(counters, "next_eval", cfg.eval_interval):
                validate()
            if due(counters, "next_checkpoint", cfg.checkpoint_interval):
                checkpoint()
            post = progress_postfix(ep_log, counters, last, postfix_keys)
            ep_log.advance(data.numel(), post)
            if counters["episodes"] >= cfg.episodes or counters["frames"] >= frame_cap:
                break
    finally:
        collector.shutdown()
        ep_log.close()
    if validation is not None and not _evaluated_now(history, counters):
        validate()  # the final policy is a candidate too
    checkpoint()
    selection = None
    if out_dir is not None:
        selection = (validation or Validation.none(cfg.select)).finish(counters, out_dir, save_policy,
            {"budget": budget(), "validation_curve": validation_curve(history)})
    n_upd = counters["updates"] - updates_at_start
    metrics = {
        "algo": agent.ALGO, "frames": counters["frames"], "updates": counters["updates"],
        "episodes": counters["episodes"], "wall_s": time.perf_counter() - t_start, "update_s": update_time,
        "updates_per_s": n_upd / update_time if update_time > 0 else None,
        "last": last, "history": history, "resumed_from": None if resume is None else str(resume),
        "budget": budget(), "selection": selection,
    }
    if out_dir is not None:
        atomic_write_text(out_dir / "metrics.json", json.dumps(json_safe(metrics), indent=2))
    return metrics


def _evaluated_now(history: dict, counters: dict) -> bool:
    evs = history.get("evaluations") or []
    return bool(evs) and evs[-1].get("frames") == counters["frames"] and evs[-1].get("updates") == counters["updates"]


def validation_curve(history: dict) -> list[dict]:
    """The validation evaluations of a run, reduced to what a registry keeps: when, and the score."""
    keep = ("frames", "episodes", "updates", "normalised_return", "return", "danger_time", "score")
    return [{k: r[k] for k in keep if k in r} for r in history.get("evaluations") or []]
