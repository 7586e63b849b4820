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

from collections import defaultdict
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import group_optimizers

from .common import (
    check_finite,
    make_actor,
    make_critic,
    make_sac_loss,
)
from .learner import AgentSpecs, AlgorithmConfig, Learner

__all__ = ["SACConfig", "MultiAgentSAC", "COMPILE_SCOPES", "grouped_optimizer"]

#: what ``SACConfig.compile`` hands to ``torch.compile`` (``SACConfig.compile_scope``)
COMPILE_SCOPES = ("step", "optimizer", "update")


@dataclass
class SACConfig(AlgorithmConfig):
    """The SAC learner's settings (defaults: docs/references.md §1 and §6)."""

    lr: float = 3e-4  # actor, critics, alpha
    hidden: int = 256  # actor and critic width
    depth: int = 2  # hidden layers of actor and critic
    gamma: float = 0.99
    tau: float = 0.005  # SoftUpdate of the target critics
    # below SAC's usual 1.0, which is large next to this task's per-step rewards (~ 0.1-1)
    alpha_init: float = 0.1
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    share_critic_params: bool | None = None  # None: the algorithm's default
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0
    compile: bool = False  # torch.compile the part of the SAC step compile_scope names
    # what `compile` hands to torch.compile: step (SACLoss + backward, and the optimiser steps: two
    # functions) | optimizer (gradient clipping, the Adam steps, the target update: one graph) |
    # update (the whole SAC step, NaN guard included, as one function)
    compile_scope: str = "step"
    deactivate_vmap: bool = False  # SACLoss(deactivate_vmap=True): the twin Q nets in a loop
    group_optimizers: bool = False  # the actor, critic and alpha Adams stepped as one

    def __post_init__(self) -> None:
        for name in ("lr", "hidden"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if self.compile_scope not in COMPILE_SCOPES:
            raise ValueError(
                f"compile_scope must be one of {COMPILE_SCOPES}, got {self.compile_scope!r}"
            )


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
        kw = {
            "hidden": cfg.hidden,
            "depth": cfg.depth,
            "obs_scale": cfg.obs_scale,
            "device": device,
        }
        self.actor = make_actor(
            obs_dim, n_agents, low, high, share_params=cfg.share_actor_params, **kw
        )
        share_q = (
            self.SHARE_CRITIC_DEFAULT
            if cfg.share_critic_params is None
            else cfg.share_critic_params
        )
        self.critic = make_critic(obs_dim, n_agents, low, high, share_params=share_q, **kw)
        self.loss, self.target_updater = make_sac_loss(self.actor, self.critic, cfg)
        self.register_buffer("absorbing_action", ((low + high) / 2.0).to(device))
        self.actor_params = [
            p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad
        ]
        self.critic_params = [
            p for p in self.loss.qvalue_network_params.values(True, True) if p.requires_grad
        ]
        self.optimizers = {
            "opt_actor": torch.optim.Adam(self.actor_params, lr=cfg.lr),
            "opt_critic": torch.optim.Adam(self.critic_params, lr=cfg.lr),
            "opt_alpha": torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr),
        }
        self._sac_optimizers = [
            self.optimizers[k] for k in ("opt_actor", "opt_critic", "opt_alpha")
        ]
        if getattr(cfg, "group_optimizers", False):
            self._sac_optimizers = [grouped_optimizer(self._sac_optimizers)]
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
    def extra_actor_loss(
        self, sac_out: TensorDictBase, expert: TensorDictBase | None, weight: torch.Tensor
    ) -> tuple[torch.Tensor, dict] | None:
        """A term of the actor's parameters only to add to SAC's actor loss, given SACLoss's output
        (e.g. MADAC's behaviour cloning), with its logs; None: none."""
        return None

    def _zero_grad(self) -> None:
        """The SAC optimisers' gradients set to zero (before the loss: its backward writes them)."""
        for opt in self._sac_optimizers:
            opt.zero_grad(set_to_none=False)

    def _forward_backward(
        self, batch: TensorDictBase, expert: TensorDictBase | None, weight: torch.Tensor
    ):
        """SACLoss on ``batch``, the extra actor term, and the backward pass: the first half of a
        SAC step (``torch.compile``d with ``cfg.compile`` and ``compile_scope="step"``)."""
        out = self.loss(batch)
        logs = {
            k: out[k].detach()
            for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy")
        }
        total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
        extra = self.extra_actor_loss(out, expert, weight)
        if extra is not None:
            term, more = extra
            total = total + term
            logs["extra_actor_loss"] = term.detach()
            logs.update(more)
        total.backward()
        return logs

    def _optimizer_step(self) -> None:
        """Gradient clipping, the Adam steps and the target update: the second half."""
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
            nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        self._adam_steps()
        self.target_updater.step()

    def _adam_steps(self) -> None:
        """The optimiser steps, in a function of their own: torch.compile traces each ``step`` as
        a graph between graph breaks, which a loop around them would turn into an eager frame."""
        for opt in self._sac_optimizers:
            opt.step()

    def _step(
        self,
        batch: TensorDictBase,
        expert: TensorDictBase | None,
        weight: torch.Tensor,
        n_update: int,
    ) -> dict[str, torch.Tensor]:
        """The whole SAC step: zeroed gradients, loss and backward, the NaN guard, then the
        optimiser steps (what ``compile_scope="update"`` hands to ``torch.compile``)."""
        self._zero_grad()
        logs = self._forward_backward(batch, expert, weight)
        check_finite(
            {k: v for k, v in logs.items() if k.startswith("loss") or k == "extra_actor_loss"},
            n_update,
        )
        self._optimizer_step()
        return logs

    def _compiled(self):
        """``(forward_backward, optimizer_step, whole step or None)``, compiled as ``cfg`` says."""
        if self._step_fns is None:
            fns = (self._forward_backward, self._optimizer_step, None)
            if getattr(self.cfg, "compile", False):
                scope = getattr(self.cfg, "compile_scope", "step")
                if scope == "step":
                    fns = (
                        torch.compile(self._forward_backward),
                        torch.compile(self._optimizer_step),
                        None,
                    )
                elif scope == "optimizer":
                    fns = (self._forward_backward, torch.compile(self._optimizer_step), None)
                else:
                    fns = (None, None, torch.compile(self._step))
            self._step_fns = fns
        return self._step_fns

    def sac_update(
        self,
        batch: TensorDictBase,
        expert: TensorDictBase | None = None,
        weight: float | torch.Tensor = 0.0,
    ) -> dict[str, torch.Tensor]:
        """One SAC step (critics, actor, alpha) and the target update, on ``batch`` as it is.

        The loss, its backward pass and the optimiser steps are two functions, which ``cfg.compile``
        hands to ``torch.compile`` (``cfg.compile_scope``: both, the optimiser steps only, or the
        whole step as one); between them the NaN guard checks every loss once, so no optimiser ever
        steps on a non-finite one. Returns the losses as detached tensors (a host round-trip only
        when they are logged)."""
        self.n_updates += 1
        forward_backward, optimizer_step, whole = self._compiled()
        w = torch.as_tensor(weight, dtype=torch.float32, device=self.absorbing_action.device)
        if whole is not None:
            return whole(batch, expert, w, self.n_updates)
        self._zero_grad()
        logs = forward_backward(batch, expert, w)
        check_finite(
            {k: v for k, v in logs.items() if k.startswith("loss") or k == "extra_actor_loss"},
            self.n_updates,
        )
        optimizer_step()
        return logs


def grouped_optimizer(optimizers: list[torch.optim.Optimizer]) -> torch.optim.Optimizer:
    """One optimiser over the parameter groups of ``optimizers`` (TorchRL's ``group_optimizers``)
    that steps them all in one call, holding the same per-parameter state as they do.

    Each of ``optimizers`` keeps its own ``state_dict`` and ``load_state_dict`` (checkpoints do
    not change), and may still be stepped alone (e.g. the actor's during behaviour cloning). Adam
    keeps its state per parameter and steps each group on its own, so one step of the group is
    the same arithmetic as one step of each."""
    grouped = group_optimizers(*optimizers)

    def share(*_) -> None:  # after each load_state_dict: its new groups and state are the group's
        state = defaultdict(dict)
        for opt in optimizers:
            for group in opt.param_groups:
                for p in group["params"]:
                    state[p] = opt.state[p]  # one dict per parameter, filled in place by either
        grouped.param_groups = [g for opt in optimizers for g in opt.param_groups]
        grouped.state = state

    share()
    for opt in optimizers:
        opt.register_load_state_dict_post_hook(share)
    return grouped
