"""MADAC: multi-agent Discriminator-Actor-Critic (FISHER stage 1, docs/references.md §4.2).

DAC (Kostrikov et al. 2019) with SAC instead of TD3, CTDE for N AUVs:

* per-AUV tanh-Gaussian actors and centralised twin Q critics over all AUVs' observations,
  absorbing flags and actions, trained with TorchRL's ``SACLoss``
  (:class:`~fisher_rl.algos.off_policy.MultiAgentSAC`);
* a discriminator (``discriminator.Discriminator``) trained on replay-buffer samples against
  expert (s, a) pairs, with gradient penalty and spectral norm; centralised (MADAC: one score
  for every AUV) or decentralised (MAIDAC: one D per AUV);
* the SAC reward of every sampled transition is relabelled with the current discriminator,
  ``log D - log(1 - D)``; the env reward is never used for learning, only logged per AUV
  (and expert-normalised with the dataset's constants) as the indicator;
* DAC's absorbing state for terminated episodes (``discriminator.absorbing_transitions``), its
  weight in the discriminator's and the critic's batches set by ``absorbing``
  (``discriminator.AbsorbingRows``: DAC's ``uniform`` replay, a fixed ``share``, or the
  ``occupancy`` weight of the absorbing state), and what the discriminator makes of expert,
  policy and absorbing rows logged at every validation evaluation (``disc_*``);
* optionally (off by default) behaviour cloning from the same expert pairs: ``bc_pretrain_updates``
  steps of the actor alone before the first collection, and a BC term in the actor loss,
  ``bc_weight`` x max(1, mean |Q|) x NLL (scaled with the Q values as TD3+BC does, so that it
  is not drowned as |Q| grows; optionally decayed to 0 over ``bc_decay_updates``). It starts
  and keeps the discriminator game near the expert where episodes are otherwise cut short
  (scenario 4's obstacles: docs/madac.md).

It trains off-policy on the one :class:`~fisher_rl.train.trainer.Trainer`: one discriminator and
one SAC update per replayed batch, ``utd`` of them per collected frame (the experiment's).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tqdm.auto import tqdm

from ..choices import AbsorbingWeighting, DiscriminatorMode
from ..data import load_transitions
from .common import (
    REWARD_KEY,
    action_normaliser,
    actor_nll,
    check_finite,
)
from .discriminator import (
    BAD_DISCRIMINATOR,
    AbsorbingRows,
    Discriminator,
    absorbing_transitions,
    discriminator_loss,
)
from .learner import AgentSpecs
from .off_policy import MultiAgentSAC, SACConfig
from .registry import check_provenance, load_actor_weights, read_checkpoint, register_policy_loader

__all__ = [
    "MADACConfig",
    "MADAC",
    "mean_abs_q",
    "make_discriminator",
    "discriminator_from_checkpoint",
]


@dataclass
class MADACConfig(SACConfig):
    """Hyperparameters of MADAC / MAIDAC: SAC's (:class:`SACConfig`) plus the discriminator's and
    the optional behaviour cloning's (defaults: docs/references.md §1 and §6).

    ``share_critic_params=None`` gives one joint Q shared by all AUVs when the discriminator is
    centralised (every AUV gets the same reward) and one centralised Q head per AUV when not.
    """

    # centralized (MADAC) | decentralized (MAIDAC)
    discriminator: DiscriminatorMode = DiscriminatorMode.centralized
    lr_discriminator: float | None = None  # default: lr
    disc_hidden: int = 256  # discriminator width (2 tanh layers)
    disc_depth: int = 2
    gp_weight: float = 1.0  # gradient-penalty factor (paper: 1.0)
    # Off by default although the paper names it: with spectral norm on every layer D is
    # 1-Lipschitz in the normalised inputs, which confines its logits, and with them the imitation
    # reward, to a narrow range; the gradient penalty (gp_weight) alone leaves D free to separate
    # expert and policy pairs. True restores the paper's setting.
    use_spectral_norm: bool = False
    disc_updates: int = 1  # discriminator updates per SAC update
    # how DAC's absorbing rows weigh in D's loss and the critic's batches: uniform (as the buffer
    # holds them, DAC's) | share (absorbing_share of every batch) | occupancy
    # (their discounted occupancy)
    absorbing: AbsorbingWeighting = AbsorbingWeighting.uniform
    absorbing_share: float = 0.1
    # the absorbing flag's value in D's input (DAC's: 1): larger puts the absorbing state farther
    # from every real (s, a), where a Lipschitz D (spectral norm, gradient
    # penalty) can score it apart
    absorbing_scale: float = 1.0
    # behaviour cloning from the expert pairs (0: off, the paper's MADAC)
    bc_pretrain_updates: int = 0  # actor-only BC steps before the first collection
    # weight of the BC NLL in SAC's actor loss, x max(1, mean |Q|) (TD3+BC's balance)
    bc_weight: float = 0.0
    # linear decay of bc_weight to 0 over this many SAC updates (0: constant)
    bc_decay_updates: int = 0

    @classmethod
    def associated_class(cls) -> type[MADAC]:
        return MADAC

    def __post_init__(self) -> None:
        super().__post_init__()
        self.discriminator = DiscriminatorMode.coerce(
            self.discriminator, "discriminator", BAD_DISCRIMINATOR
        )
        self.absorbing = AbsorbingWeighting.coerce(self.absorbing, "absorbing")
        if not 0.0 <= self.absorbing_share < 1.0:
            raise ValueError(f"absorbing_share must be in [0, 1), got {self.absorbing_share}")
        if not self.absorbing_scale > 0:
            raise ValueError(f"absorbing_scale must be > 0, got {self.absorbing_scale}")
        if not self.disc_hidden > 0:
            raise ValueError(f"disc_hidden must be > 0, got {self.disc_hidden}")
        for name in (
            "disc_updates",
            "gp_weight",
            "bc_pretrain_updates",
            "bc_weight",
            "bc_decay_updates",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


def mean_abs_q(sac_out: TensorDictBase) -> torch.Tensor:
    """|mean min-Q| of the actor's actions in one ``SACLoss`` output, recovered from what it
    returns: ``loss_actor = alpha * mean(log pi) - mean(min Q)`` and ``entropy = -mean(log pi)``."""
    return (-sac_out["alpha"] * sac_out["entropy"] - sac_out["loss_actor"]).detach().abs()


def make_discriminator(
    cfg: MADACConfig, obs_dim: int, n_agents: int, low, high, device="cpu"
) -> Discriminator:
    """The discriminator that ``cfg`` describes (centralised or per AUV, its width and depth)."""
    return Discriminator(
        obs_dim,
        n_agents,
        low,
        high,
        mode=cfg.discriminator,
        hidden=cfg.disc_hidden,
        depth=cfg.disc_depth,
        obs_scale=cfg.obs_scale,
        use_spectral_norm=cfg.use_spectral_norm,
        absorbing_scale=cfg.absorbing_scale,
        device=device,
    )


class MADAC(MultiAgentSAC):
    """Multi-agent SAC whose reward is the discriminator's, plus the discriminator.

    ``experts``: the demonstrations' flat transitions (``[T]``, the env's N and observation); the
    discriminator's expert batches, and the behaviour-cloning pairs, are drawn from them."""

    EXPERTS = True

    def __init__(
        self,
        cfg: MADACConfig,
        specs: AgentSpecs,
        experiment=None,
        *,
        experts: TensorDictBase | None = None,
    ):
        self.SHARE_CRITIC_DEFAULT = cfg.discriminator == "centralized"
        super().__init__(cfg, specs, experiment)
        obs_dim, n_agents, device = specs.obs_dim, specs.n_agents, specs.device
        low = torch.as_tensor(specs.action_low, dtype=torch.float32)
        high = torch.as_tensor(specs.action_high, dtype=torch.float32)
        self.disc = make_discriminator(cfg, obs_dim, n_agents, low, high, device=device)
        self.optimizers["opt_discriminator"] = torch.optim.Adam(
            self.disc.parameters(), lr=cfg.lr_discriminator or cfg.lr
        )
        # [low, high] -> [-1, 1], for BC
        self.action_to_unit = action_normaliser(low, high).to(device)
        self.absorbing_rows = AbsorbingRows(
            cfg.absorbing, cfg.absorbing_share, cfg.gamma, obs_dim, n_agents, self.absorbing_action
        ).to(device)
        self.progress = bool(getattr(experiment, "progress", False))
        self.expert = None
        if experts is not None:
            batch_size = getattr(experiment, "batch_size", 256)
            self.expert = load_transitions(
                absorbing_transitions(experts.reshape(-1), self.absorbing_action),
                batch_size=batch_size,
                device=device,
            )

    @property
    def ALGO(self) -> str:  # noqa: N802 - the class attribute of MultiAgentSAC, per instance here
        return "madac" if self.cfg.discriminator == "centralized" else "maidac"

    def checkpoint_modules(self) -> dict:
        return {
            **super().checkpoint_modules(),
            "discriminator": self.disc,
            "absorbing_rows": self.absorbing_rows,
        }

    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        """The policy's flat env transitions -> replay-buffer rows (absorbing states, agent-level
        flags), counted for the absorbing share."""
        rows = absorbing_transitions(td.reshape(-1), self.absorbing_action)
        self.absorbing_rows.count(rows)
        return rows

    def diagnostics(self) -> dict[str, float]:
        """The discriminator's logits on expert, policy and absorbing rows, its accuracy and the
        absorbing share of the buffer and of its batches, since the last evaluation."""
        return self.absorbing_rows.diagnostics(self.disc)

    def step_signals(self, flat: TensorDictBase) -> dict[str, torch.Tensor]:
        return {"disc_return": self.disc.reward(flat).squeeze(-1)}

    def update_discriminator(
        self, policy: TensorDictBase, expert: TensorDictBase
    ) -> dict[str, torch.Tensor]:
        out = discriminator_loss(self.disc, expert, policy, self.cfg.gp_weight)
        check_finite({"discriminator loss": out["loss"]}, self.n_updates)
        self.absorbing_rows.record(policy, out)
        out.pop("policy_logits")
        opt = self.optimizers["opt_discriminator"]
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()
        # tensors: no host round-trip until logged
        return {f"disc_{k}": v.detach() for k, v in out.items()}

    def bc_loss(self, expert: TensorDictBase) -> torch.Tensor:
        """Negative log-likelihood of the expert actions under the actor, per AUV and step
        (:func:`~fisher_rl.algos.common.actor_nll`; absorbing rows carry no expert
        action and are left out)."""
        return actor_nll(self.actor, self.action_to_unit, expert)

    def bc_weight_now(self) -> float:
        """``bc_weight`` after ``n_updates`` SAC updates (linear decay over
        ``bc_decay_updates``)."""
        cfg = self.cfg
        if cfg.bc_decay_updates == 0:
            return cfg.bc_weight
        return cfg.bc_weight * max(0.0, 1.0 - self.n_updates / cfg.bc_decay_updates)

    def pretrain(self) -> dict[str, float]:
        """``bc_pretrain_updates`` actor-only BC steps on batches of the expert
        buffer (``self.expert``)."""
        expert = self.expert
        opt, out = self.optimizers["opt_actor"], {}
        steps = range(self.cfg.bc_pretrain_updates)
        if self.progress and self.cfg.bc_pretrain_updates:
            steps = tqdm(
                steps, desc="BC pretraining", unit="update", dynamic_ncols=True, leave=False
            )
        for step in steps:
            loss = self.bc_loss(expert.sample())
            check_finite({"BC pretraining loss": loss}, step)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if self.cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
            opt.step()
            out = {"bc_pretrain_loss": float(loss.detach())}
        return out

    def update_policy(self, batch: TensorDictBase, expert: TensorDictBase | None = None) -> dict:
        """One SAC step on ``batch`` with its rewards relabelled by the discriminator (plus the
        weighted BC term on the expert ``batch`` while ``bc_weight_now() > 0``)."""
        batch.set(("next", *REWARD_KEY), self.disc.reward(batch))
        w = self.bc_weight_now() if expert is not None else 0.0
        if w <= 0:
            return self.sac_update(batch)
        out = self.sac_update(batch, expert, w)
        return {**out, "bc_weight": w}

    def extra_actor_loss(self, sac_out, expert, weight):
        """TD3+BC's balance: the BC term grows with the Q values it competes with."""
        if expert is None:
            return None
        bc = self.bc_loss(expert)
        q_scale = mean_abs_q(sac_out).clamp_min(1.0)
        return weight * q_scale * bc, {"bc_loss": bc.detach(), "bc_q_scale": q_scale}

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        expert = self.expert
        out = {}
        batch = self.absorbing_rows.mix(batch)  # D and the critic see the same rows
        e_batch = None
        for _ in range(self.cfg.disc_updates):
            e_batch = expert.sample()
            out.update(self.update_discriminator(batch, e_batch))
        if e_batch is None and self.bc_weight_now() > 0:
            e_batch = expert.sample()
        out.update(self.update_policy(batch, e_batch))
        return out


def discriminator_from_checkpoint(path, env) -> Discriminator:
    """The trained discriminator of the MADAC / MAIDAC checkpoint ``path``, for ``env`` (checked
    against it), in eval mode: what scores offline episodes for stage 2 without a reward."""
    state = read_checkpoint(path)
    check_provenance(path, state["extra"], algo=("madac", "maidac"), env=env)
    cfg = MADACConfig.from_record(state["extra"]["config"])
    specs = AgentSpecs.of_env(env)
    disc = make_discriminator(
        cfg, specs.obs_dim, specs.n_agents, specs.action_low.cpu(), specs.action_high.cpu()
    )
    disc.load_state_dict(state["modules"]["discriminator"])
    return disc.eval()


@register_policy_loader("madac", "maidac")
def policy_from_checkpoint(state: dict, env):
    """The trained actor of a MADAC / MAIDAC checkpoint, for ``env``."""
    agent = MADAC(MADACConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env))
    load_actor_weights(agent, state["modules"])
    return agent.actor
