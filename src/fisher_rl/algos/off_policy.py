"""Multi-agent SAC with CTDE: the learner MADAC and MASAC share.

* :class:`SACConfig`: the SAC learner's own settings (networks, optimiser, SAC's constants); the
  loop and the collection are the experiment's (:class:`~fisher_rl.train.config.ExperimentConfig`).
* :class:`MultiAgentSAC`: per-AUV actors, centralised twin critics, TorchRL ``SACLoss`` +
  ``SoftUpdate`` and their optimisers; :meth:`MultiAgentSAC.sac_update` is one gradient step on
  a batch whose ``("next", "agents", "reward")`` is already what the algorithm learns from.

An algorithm plugs in by subclassing :class:`MultiAgentSAC` and defining ``ALGO`` (its name in
checkpoints), :meth:`~MultiAgentSAC.transitions` (env batch -> buffer rows),
:meth:`~MultiAgentSAC.update` (one update from a buffer batch) and optionally
:meth:`~MultiAgentSAC.step_signals` (extra per-step, per-AUV values to log). It trains off-policy:
a collector fills a replay buffer (:class:`~fisher_rl.train.sources.OffPolicySource`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn

from .common import (
    check_finite,
    make_actor,
    make_critic,
    make_sac_loss,
)
from .learner import AgentSpecs, AlgorithmConfig, Learner

__all__ = ["SACConfig", "MultiAgentSAC"]


@dataclass
class SACConfig(AlgorithmConfig):
    """The SAC learner's settings (defaults: docs/references.md §1 and §6)."""

    lr: float = 3e-4  # actor, critics, alpha
    hidden: int = 256  # actor and critic width
    depth: int = 2  # hidden layers of actor and critic
    gamma: float = 0.99
    tau: float = 0.005  # SoftUpdate of the target critics
    alpha_init: float = 0.1  # every run in docs/results.md used 0.1 (SAC's usual 1.0 is large next to rewards ~ 0.1-1)
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    share_critic_params: bool | None = None  # None: the algorithm's default
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0
    compile: bool = False  # torch.compile the SAC step (loss, backward, optimiser steps; the first takes ~1 min)

    def __post_init__(self) -> None:
        for name in ("lr", "hidden"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")


class MultiAgentSAC(Learner):
    """Per-AUV tanh-Gaussian actors + centralised twin critics + ``SACLoss`` (CTDE)."""

    ALGO = "sac"
    #: critic heads when ``cfg.share_critic_params`` is None: False = one centralised Q per AUV
    SHARE_CRITIC_DEFAULT = False

    def __init__(self, cfg: SACConfig, specs: AgentSpecs, experiment=None):
        super().__init__()
        self.cfg, self.specs = cfg, specs
        obs_dim, n_agents, device = specs.obs_dim, specs.n_agents, specs.device
        low = torch.as_tensor(specs.action_low, dtype=torch.float32)
        high = torch.as_tensor(specs.action_high, dtype=torch.float32)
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

    SOURCE = "off_policy"

    # -- what an algorithm defines
    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        """Flat env transitions -> replay-buffer rows."""
        raise NotImplementedError

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One update from a replay-buffer ``batch``."""
        raise NotImplementedError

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
