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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from ..choices import LoggerBackend, Selection
from ..eval.validation import Validation
from ..train.learner import Learner
from .common import (
    check_finite,
    make_actor,
    make_critic,
    make_sac_loss,
)

__all__ = ["SACConfig", "MultiAgentSAC", "train_off_policy"]


@dataclass
class SACConfig:
    """SAC learner and off-policy loop (defaults: docs/references.md §1 and §6)."""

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
    patience: int = 0  # stop after this many validations in a row without a new best (0: whole budget)
    min_delta: float = 0.0  # the gain over the best validation score that counts as one for patience
    patience_after: int = 0  # patience counts from this many episodes (online) / updates (offline) on
    # online: and from this many env frames on (episodes are short while a policy loses the target early,
    # so an episode count alone can start patience within the first few full-length episodes' frames)
    patience_after_frames: int = 0
    eval_episodes: int | None = None  # validation episodes per evaluation (None: the suite's)
    select: Selection = Selection.best  # the policy the run keeps (policy.pt): best on validation | last
    checkpoint_interval: int = 50  # episodes between checkpoints (0: only the final one)
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    share_critic_params: bool | None = None  # None: the algorithm's default
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0
    num_threads: int = 1
    compile: bool = False  # torch.compile the SAC step (loss, backward, optimiser steps; the first takes ~1 min)
    logger: LoggerBackend = LoggerBackend.csv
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
        self.select = Selection.coerce(self.select, "select")
        self.logger = LoggerBackend.coerce(self.logger, "logger")


class MultiAgentSAC(Learner):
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
        self._sac_optimizers = [self.optimizers[k] for k in ("opt_actor", "opt_critic", "opt_alpha")]
        self._step_fns = None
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

    def pretrain(self) -> dict[str, float]:
        """Updates before the first collection (e.g. behaviour cloning, on ``self.expert``); none by default."""
        return {}

    def provenance(self) -> dict:
        """What else the checkpoint records about this agent (e.g. the reward setting)."""
        return {}

    def checkpoint_modules(self) -> dict:
        """What a checkpoint stores (``loss`` holds actor, critics, targets and log alpha)."""
        return {"loss": self.loss, **self.optimizers}

    # -- the shared SAC step
    def extra_actor_loss(self, sac_out: TensorDictBase, expert: TensorDictBase | None,
                         weight: torch.Tensor) -> tuple[torch.Tensor, dict] | None:
        """A term of the actor's parameters only to add to SAC's actor loss, given SACLoss's output
        (e.g. MADAC's behaviour cloning), with its logs; None: none."""
        return None

    def _forward_backward(self, batch: TensorDictBase, expert: TensorDictBase | None, weight: torch.Tensor):
        """SACLoss on ``batch``, the extra actor term, and the backward pass: the first half of a
        SAC step (``torch.compile``d as one graph with ``cfg.compile``)."""
        out = self.loss(batch)
        logs = {k: out[k].detach() for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy")}
        total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
        extra = self.extra_actor_loss(out, expert, weight)
        if extra is not None:
            term, more = extra
            total = total + term
            logs["extra_actor_loss"] = term.detach()
            logs.update(more)
        for opt in self._sac_optimizers:
            opt.zero_grad(set_to_none=False)
        total.backward()
        return logs

    def _optimizer_step(self) -> None:
        """Gradient clipping, the three Adam steps and the target update: the second half."""
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
            nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        for opt in self._sac_optimizers:
            opt.step()
        self.target_updater.step()

    def _compiled(self):
        if self._step_fns is None:
            if getattr(self.cfg, "compile", False):
                self._step_fns = (torch.compile(self._forward_backward), torch.compile(self._optimizer_step))
            else:
                self._step_fns = (self._forward_backward, self._optimizer_step)
        return self._step_fns

    def sac_update(self, batch: TensorDictBase, expert: TensorDictBase | None = None,
                   weight: float | torch.Tensor = 0.0) -> dict[str, torch.Tensor]:
        """One SAC step (critics, actor, alpha) and the target update, on ``batch`` as it is.

        The loss, its backward pass and the optimiser steps are two functions that ``cfg.compile``
        hands to ``torch.compile``; between them the NaN guard checks every loss once, so no
        optimiser ever steps on a non-finite one. Returns the losses as detached tensors (a host
        round-trip only when they are logged)."""
        self.n_updates += 1
        forward_backward, optimizer_step = self._compiled()
        w = torch.as_tensor(weight, dtype=torch.float32, device=self.absorbing_action.device)
        logs = forward_backward(batch, expert, w)
        check_finite({k: v for k, v in logs.items() if k.startswith("loss") or k == "extra_actor_loss"},
                     self.n_updates)
        optimizer_step()
        return logs


def train_off_policy(agent: MultiAgentSAC, env, *, expert=None, seed: int = 0, out_dir=None,
                     normalise: Callable | None = None, validation: Validation | None = None, eval_env=None,
                     logger=None, resume=None, extra: dict | None = None, postfix_keys=(),
                     budget_counts: dict | None = None, upstream_budgets=()) -> dict:
    """Train ``agent`` off-policy on ``env`` (``num_envs`` batched envs) with the
    :class:`~fisher_rl.train.trainer.Trainer` and an :class:`~fisher_rl.train.sources.OffPolicySource`.

    Every ``eval_interval`` episodes and at the end the actor runs on ``validation`` (or on a
    plain ``eval_env``, wrapped as one); the run keeps its best (``select="best"``) or last policy
    as ``policy.pt``.  ``out_dir`` receives ``checkpoint.pt`` (every ``checkpoint_interval``
    episodes and at the end; it resumes exactly, episodes in flight included), a policy-only
    snapshot of each checkpoint (``snapshots/episode<k>.pt``), ``best_policy.pt``, ``policy.pt``
    and ``metrics.json``; ``resume`` is a checkpoint to continue from (refused when written by
    another algorithm or for another scenario / N / observation size).  ``budget_counts``
    (expert episodes and frames read) and ``upstream_budgets`` go into the run's budget.
    """
    from ..train.episodes import base_env, training_env
    from ..train.sources import OffPolicySource
    from ..train.trainer import Trainer

    cfg: SACConfig = agent.cfg
    if validation is None and eval_env is not None:
        validation = Validation.of_env(eval_env, normalise, cfg.select)
    tenv = env if hasattr(env, "base_env") else training_env(env)
    agent.expert = expert
    source = OffPolicySource(tenv, agent.actor, agent.transitions, cfg, expert=expert,
                             step_signals=agent.step_signals, normalise=_tensor_normaliser(normalise))
    trainer = Trainer(agent, source, cfg, base_env(tenv), validation=validation, out_dir=out_dir, seed=seed,
                      logger=logger, resume=resume, extra=extra, budget_counts=budget_counts,
                      upstream_budgets=upstream_budgets, snapshot_every_checkpoint=True, postfix_keys=postfix_keys)
    return trainer.run()


def _tensor_normaliser(normalise: Callable | None) -> Callable | None:
    """``normalise`` (return -> normalised return, on floats) applied to a tensor of returns."""
    if normalise is None:
        return None
    probe = normalise(0.0), normalise(1.0)  # affine: (ret - random) / (expert - random)
    a, b = probe[1] - probe[0], probe[0]
    return lambda ret: ret * a + b
