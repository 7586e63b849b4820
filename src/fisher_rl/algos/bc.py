"""Behaviour cloning (BC): MADAC's actor fitted to the expert's (observation, action) pairs.

The baseline every imitation-learning result is read against: no env frames, no reward, no
discriminator. The policy is the same per-AUV tanh-Gaussian actor as MADAC's and MASAC's
(:func:`~fisher_rl.algos.common.make_actor`, same width, depth and input scaling), trained by
the negative log-likelihood of the expert actions (:func:`~fisher_rl.algos.common.actor_nll`, the
term MADAC's optional BC warm start uses too) on the :class:`~fisher_rl.train.trainer.Trainer` with an
:class:`~fisher_rl.train.sources.OfflineSource` over the demonstrations, and kept by early
stopping on the validation suite like every other learner.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn

from ..choices import LoggerBackend
from ..data import load_transitions
from ..train.learner import Learner
from ..train.sources import OfflineSource
from ..train.trainer import LoopConfig, Trainer
from ..utils.threads import restores_torch_threads
from .common import (
    ACTION_KEY,
    OBS_KEY,
    action_normaliser,
    actor_nll,
    check_finite,
    config_from,
    make_actor,
)
from .registry import register_policy_loader

__all__ = ["BCConfig", "BC", "train_bc"]


@dataclass
class BCConfig(LoopConfig):
    """BC's settings: the loop's (budget in updates, validation, patience, checkpoints) and its own."""

    updates: int = 20_000  # a cap: patience ends a run on validation
    eval_interval: int = 250  # updates between validation evaluations
    patience: int = 8
    checkpoint_interval: int = 1000
    eval_episodes: int | None = None  # validation episodes per evaluation (None: the suite's)
    lr: float = 3e-4
    batch_size: int = 256
    hidden: int = 256  # as MADAC's actor
    depth: int = 2
    obs_scale: float = 0.05
    share_actor_params: bool = True
    grad_clip: float = 10.0
    logger: LoggerBackend = LoggerBackend.csv
    progress: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("lr", "batch_size", "hidden", "updates"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(f"eval_episodes must be >= 1 or null (the suite's), got {self.eval_episodes}")
        self.logger = LoggerBackend.coerce(self.logger, "logger")


class BC(Learner):
    """MADAC's actor and one Adam optimiser on the NLL of the expert actions."""

    ALGO = "bc"

    def __init__(self, cfg: BCConfig, obs_dim: int, n_agents: int, low, high, device="cpu"):
        super().__init__()
        self.cfg = cfg
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.actor = make_actor(obs_dim, n_agents, low, high, hidden=cfg.hidden, depth=cfg.depth,
                                share_params=cfg.share_actor_params, obs_scale=cfg.obs_scale, device=device)
        self.to_unit = action_normaliser(low, high).to(device)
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


@restores_torch_threads
def train_bc(cfg, env, expert_td: TensorDictBase, *, seed: int = 0, out_dir=None, validation=None, logger=None,
             resume=None, extra: Mapping | None = None) -> tuple[BC, dict]:
    """Fit :class:`BC` to the (observation, action) pairs of ``expert_td`` (flat expert transitions
    for ``env``'s N and observation) on the Trainer; returns the learner and the run's metrics."""
    cfg = config_from(BCConfig, cfg)
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(seed)
    learner = BC(cfg, env.obs_dim, env.n_agents, env._act_low, env._act_high, device=env.device)
    data = load_transitions(expert_td.select(OBS_KEY, ACTION_KEY), batch_size=cfg.batch_size, device=env.device)
    episodes = int(torch.unique(expert_td.get("episode")).numel()) if "episode" in expert_td.keys() else 0
    trainer = Trainer(learner, OfflineSource(data), cfg, env, validation=validation, out_dir=out_dir, seed=seed,
                      logger=logger, resume=resume, extra=extra,
                      budget_counts={"expert_episodes": episodes, "expert_frames": int(expert_td.numel())},
                      postfix_keys=(("loss_bc", "nll"),))
    return learner, trainer.run()


@register_policy_loader("bc")
def policy_from_checkpoint(state: Mapping, env):
    """The actor of a BC checkpoint or policy file, for ``env``."""
    cfg = BCConfig(**state["extra"]["config"])
    learner = BC(cfg, env.obs_dim, env.n_agents, env._act_low, env._act_high, device=env.device)
    learner.actor.load_state_dict(state["modules"]["actor"])
    return learner.actor
