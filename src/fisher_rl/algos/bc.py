"""Behaviour cloning (BC): MADAC's actor fitted to the expert's (observation, action) pairs.

The baseline every imitation-learning result is read against: no env frames, no reward, no
discriminator. The policy is the same per-AUV tanh-Gaussian actor as MADAC's and MASAC's
(:func:`~fisher_rl.algos.common.make_actor`, same width, depth and input scaling), trained by the
negative log-likelihood of the expert actions (:func:`~fisher_rl.algos.common.actor_nll`, the term
MADAC's optional BC warm start uses too) on batches of the demonstrations
(``SOURCE = "demonstrations"``), and kept by early stopping on the validation suite like every
other learner.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn

from .common import action_normaliser, actor_nll, check_finite, make_actor
from .learner import AgentSpecs, AlgorithmConfig, Learner
from .registry import register_policy_loader

__all__ = ["BCConfig", "BC"]


@dataclass
class BCConfig(AlgorithmConfig):
    """BC's own settings: the actor's (as MADAC's) and its optimiser's."""

    lr: float = 3e-4
    hidden: int = 256
    depth: int = 2
    obs_scale: float = 0.05
    share_actor_params: bool = True
    grad_clip: float = 10.0

    @classmethod
    def associated_class(cls) -> type[BC]:
        return BC

    def __post_init__(self) -> None:
        for name in ("lr", "hidden"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class BC(Learner):
    """MADAC's actor and one Adam optimiser on the NLL of the expert actions."""

    ALGO = "bc"
    SOURCE = "demonstrations"

    def __init__(self, cfg: BCConfig, specs: AgentSpecs, experiment=None):
        super().__init__()
        self.cfg, self.specs = cfg, specs
        low = torch.as_tensor(specs.action_low, dtype=torch.float32)
        high = torch.as_tensor(specs.action_high, dtype=torch.float32)
        self.actor = make_actor(
            specs.obs_dim,
            specs.n_agents,
            low,
            high,
            hidden=cfg.hidden,
            depth=cfg.depth,
            share_params=cfg.share_actor_params,
            obs_scale=cfg.obs_scale,
            device=specs.device,
        )
        self.to_unit = action_normaliser(low, high).to(specs.device)
        self.optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)

    def update(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = actor_nll(self.actor, self.to_unit, batch)
        self.n_updates += 1
        check_finite({"BC loss": loss}, self.n_updates)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.grad_clip)
        self.optim.step()
        return {"loss_bc": loss.detach()}

    def checkpoint_modules(self) -> dict:
        return {"actor": self.actor, "optim": self.optim}


@register_policy_loader("bc")
def policy_from_checkpoint(state: Mapping, env):
    """The actor of a BC checkpoint or policy file, for ``env``."""
    learner = BC(BCConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env))
    learner.actor.load_state_dict(state["modules"]["actor"])
    return learner.actor
