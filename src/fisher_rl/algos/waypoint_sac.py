"""The point-reaching SAC: the learner of the sim2sim expert's waypoint policy
(docs/references.md §4.1).

One AUV in :class:`~fisher_rl.envs.waypoint.WaypointEnv` learns to follow a moving goal point with
plain TorchRL SAC (``SACLoss`` with two Q-nets, ``SoftUpdate``), trained off-policy on the one
:class:`~fisher_rl.train.trainer.Trainer` like MADAC and MASAC. What makes it reach its tracking
error within a CPU budget (docs of :mod:`fisher_rl.experts.waypoint_policy`): every transition also
stored mirrored about the AUV's x axis (``mirror``), potential-based shaping of the rewards it
learns from (``progress_shaping``), fine goal inputs (``fine_gain``), ``gamma = 0.97``, and an EMA
of the actor's weights (``ema_decay``), which is the policy that validation
scores and the run keeps.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import List  # noqa: UP035 (OmegaConf needs typing.List)

import torch
from tensordict import TensorDictBase
from torchrl.objectives import SACLoss, SoftUpdate

from ..envs.waypoint import OBS_DIM
from ..experts.waypoint_policy import (
    DEFAULT_OBS_SCALE,
    make_waypoint_actor,
    make_waypoint_qvalue,
    mirrored,
    shaped,
)
from .common import check_finite
from .learner import AgentSpecs, AlgorithmConfig, Learner
from .registry import register_policy_loader

__all__ = ["WaypointSACConfig", "WaypointSAC", "WAYPOINT_KEYS"]

#: what the replay buffer keeps of a step
WAYPOINT_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


@dataclass
class WaypointSACConfig(AlgorithmConfig):
    """The point-reaching SAC's settings (the defaults are those of the shipped weights)."""

    hidden: List[int] = field(default_factory=lambda: [256, 256])  # noqa: UP006
    obs_scale: List[float] = field(default_factory=lambda: list(DEFAULT_OBS_SCALE))  # noqa: UP006
    fine_gain: float = 2.0  # 1/m: extra tanh(fine_gain * goal rel. position) inputs; 0 = none
    mirror: bool = True  # also store every transition reflected y -> -y (the task's symmetry)
    # potential-based shaping in the SAC targets only: r + k (d - gamma d'), d = AUV-goal
    # distance (Ng et al. 1999: the optimal policy is unchanged; approaching pays at once)
    progress_shaping: float = 5.0
    # the deployed actor is an exponential moving average of the trained one's weights (smooths
    # SAC's step-to-step oscillation); 0 = the trained weights
    ema_decay: float = 0.999  # per gradient step
    lr_actor: float = 3e-4
    lr_critic: float = 3e-4
    lr_alpha: float = 3e-4
    # actor and critic learning rates decay linearly to this fraction over lr_decay_updates updates
    lr_final_fraction: float = 1.0
    lr_decay_updates: int = 35_000
    gamma: float = 0.97
    tau: float = 0.005  # SoftUpdate: target <- (1 - tau) target + tau online
    alpha_init: float = 0.1
    target_entropy: float = -2.0  # of the 2-D action ("auto" = -2); lower = less exploration
    grad_clip: float = 10.0

    @classmethod
    def associated_class(cls) -> type[WaypointSAC]:
        return WaypointSAC

    def __post_init__(self) -> None:
        if len(self.obs_scale) != OBS_DIM:
            raise ValueError(f"obs_scale needs {OBS_DIM} entries, got {len(self.obs_scale)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if not 0 < self.lr_final_fraction <= 1 or self.lr_decay_updates < 1:
            raise ValueError(
                f"lr_final_fraction must be in (0, 1] and lr_decay_updates >= 1, got "
                f"{self.lr_final_fraction}, {self.lr_decay_updates}"
            )


class WaypointSAC(Learner):
    """Actor, twin Q-nets, ``SACLoss``, its optimisers and the actor's EMA."""

    ALGO = "waypoint"
    SOURCE = "off_policy"
    PROGRESS_KEYS = (("loss_qvalue", "q"),)

    def __init__(self, cfg: WaypointSACConfig, specs: AgentSpecs, experiment=None):
        super().__init__()
        self.cfg, self.specs = cfg, specs
        bounds = (specs.action_low, specs.action_high)
        net = {
            "hidden": cfg.hidden,
            "obs_scale": cfg.obs_scale,
            "fine_gain": cfg.fine_gain,
            "bounds": bounds,
        }
        self.actor = make_waypoint_actor(**net)
        qvalue = make_waypoint_qvalue(**net)
        self.ema_actor = copy.deepcopy(self.actor) if cfg.ema_decay > 0 else None
        self.loss = SACLoss(
            self.actor,
            qvalue,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=cfg.alpha_init,
            target_entropy=cfg.target_entropy,
            action_spec=self.actor.spec,
        )
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=cfg.tau)
        self.actor_params = [
            p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad
        ]
        self.critic_params = [
            p for p in self.loss.qvalue_network_params.values(True, True) if p.requires_grad
        ]
        self.optimizers = {
            "opt_actor": torch.optim.Adam(self.actor_params, lr=cfg.lr_actor),
            "opt_critic": torch.optim.Adam(self.critic_params, lr=cfg.lr_critic),
            "opt_alpha": torch.optim.Adam([self.loss.log_alpha], lr=cfg.lr_alpha),
        }
        # the linear decay of the actor's and the critic's learning rates (torch's scheduler)
        self.schedulers = {
            k: torch.optim.lr_scheduler.LinearLR(
                self.optimizers[k],
                start_factor=1.0,
                end_factor=cfg.lr_final_fraction,
                total_iters=cfg.lr_decay_updates,
            )
            for k in ("opt_actor", "opt_critic")
        }

    # -- the policy
    def policy(self):
        return self.actor  # what collects: the trained weights, exploring

    def kept_actor(self):
        """The actor that is validated and kept: the EMA copy when ``ema_decay > 0``."""
        return self.ema_actor if self.ema_actor is not None else self.actor

    def policy_modules(self) -> dict:
        return {"actor": self.kept_actor()}

    def validation_policies(self, tasks) -> dict:
        return {t: self.kept_actor() for t in tasks}

    def checkpoint_modules(self) -> dict:
        mods = {
            "loss": self.loss,
            **self.optimizers,
            **{f"sched_{k}": v for k, v in self.schedulers.items()},
        }
        return {**mods, "ema_actor": self.ema_actor} if self.ema_actor is not None else mods

    # -- data and updates
    def transitions(self, flat: TensorDictBase) -> TensorDictBase:
        """The stored keys of flat env steps, shaped (``progress_shaping``) and
        mirrored (``mirror``)."""
        rows = flat.select(*WAYPOINT_KEYS)
        if self.cfg.progress_shaping:
            rows = shaped(rows, self.cfg.progress_shaping, self.cfg.gamma)
        return torch.cat((rows, mirrored(rows))) if self.cfg.mirror else rows

    def update(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        out = self.loss(batch)
        self.n_updates += 1
        losses = {k: out[k] for k in ("loss_qvalue", "loss_actor", "loss_alpha")}
        check_finite(losses, self.n_updates)
        for opt in self.optimizers.values():
            opt.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        torch.nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
        torch.nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        for opt in self.optimizers.values():
            opt.step()
        self.target_updater.step()
        if self.ema_actor is not None:
            with torch.no_grad():
                torch._foreach_lerp_(
                    list(self.ema_actor.parameters()),
                    list(self.actor.parameters()),
                    1.0 - self.cfg.ema_decay,
                )
        for sched in self.schedulers.values():
            sched.step()
        return {k: out[k].detach() for k in ("loss_qvalue", "loss_actor", "alpha", "entropy")}


@register_policy_loader("waypoint")
def policy_from_checkpoint(state: Mapping, env):
    """The kept actor of a point-reaching SAC checkpoint or policy file, for
    ``env`` (a WaypointEnv)."""
    learner = WaypointSAC(
        WaypointSACConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env)
    )
    modules = state["modules"]
    if "actor" in modules:  # a policy file: the kept actor alone
        learner.actor.load_state_dict(modules["actor"])
        return learner.actor.eval()
    learner.load_state_dict(modules)
    return learner.kept_actor().eval()
