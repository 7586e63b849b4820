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

:func:`train_madac` runs :func:`~fisher_rl.algos.off_policy.train_off_policy`: one
discriminator and ``utd`` SAC updates per collected frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from ..choices import AbsorbingWeighting, DiscriminatorMode
from ..data import load_transitions
from ..utils.threads import restores_torch_threads
from .common import (
    OBS_KEY,
    REWARD_KEY,
    action_normaliser,
    actor_nll,
    check_finite,
    config_from,
)
from .discriminator import (
    BAD_DISCRIMINATOR,
    AbsorbingRows,
    Discriminator,
    absorbing_transitions,
    discriminator_loss,
)
from .off_policy import MultiAgentSAC, SACConfig, train_off_policy
from .registry import load_actor_weights, register_policy_loader

__all__ = ["MADACConfig", "MADAC", "train_madac", "select_expert_episodes", "expert_for_env", "mean_abs_q"]


@dataclass
class MADACConfig(SACConfig):
    """Hyperparameters of MADAC / MAIDAC: SAC and the loop (:class:`SACConfig`) plus the
    discriminator's (defaults: docs/references.md §1 and §6).

    ``share_critic_params=None`` gives one joint Q shared by all AUVs when the discriminator is
    centralised (every AUV gets the same reward) and one centralised Q head per AUV when not.
    """

    discriminator: DiscriminatorMode = DiscriminatorMode.centralized  # centralized (MADAC) | decentralized (MAIDAC)
    lr_discriminator: float | None = None  # default: lr
    disc_hidden: int = 256  # discriminator width (2 tanh layers)
    disc_depth: int = 2
    gp_weight: float = 1.0  # gradient-penalty factor (paper: 1.0)
    # Off by default although the paper names it: with spectral norm on every layer D is
    # 1-Lipschitz in the normalised inputs, its logits stay within +-0.2 and MADAC on scenario 1
    # peaked at 0.79 and collapsed to 0.19 by episode 100; without it (GP 1 only) it reached 0.92
    # by episode 40 (docs/results.md, Fig. 3). True restores the paper's setting.
    use_spectral_norm: bool = False
    disc_updates: int = 1  # discriminator updates per SAC update
    # how DAC's absorbing rows weigh in D's loss and the critic's batches: uniform (as the buffer holds
    # them, DAC's) | share (absorbing_share of every batch) | occupancy (their discounted occupancy)
    absorbing: AbsorbingWeighting = AbsorbingWeighting.uniform
    absorbing_share: float = 0.1
    # the absorbing flag's value in D's input (DAC's: 1): larger puts the absorbing state farther from
    # every real (s, a), where a Lipschitz D (spectral norm, gradient penalty) can score it apart
    absorbing_scale: float = 1.0
    # behaviour cloning from the expert pairs (0: off, the paper's MADAC)
    bc_pretrain_updates: int = 0  # actor-only BC steps before the first collection
    bc_weight: float = 0.0  # weight of the BC NLL in SAC's actor loss, x max(1, mean |Q|) (TD3+BC's balance)
    bc_decay_updates: int = 0  # linear decay of bc_weight to 0 over this many SAC updates (0: constant)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.discriminator = DiscriminatorMode.coerce(self.discriminator, "discriminator", BAD_DISCRIMINATOR)
        self.absorbing = AbsorbingWeighting.coerce(self.absorbing, "absorbing")
        if not 0.0 <= self.absorbing_share < 1.0:
            raise ValueError(f"absorbing_share must be in [0, 1), got {self.absorbing_share}")
        if not self.absorbing_scale > 0:
            raise ValueError(f"absorbing_scale must be > 0, got {self.absorbing_scale}")
        if not self.disc_hidden > 0:
            raise ValueError(f"disc_hidden must be > 0, got {self.disc_hidden}")
        for name in ("disc_updates", "gp_weight", "bc_pretrain_updates", "bc_weight", "bc_decay_updates"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


def mean_abs_q(sac_out: TensorDictBase) -> torch.Tensor:
    """|mean min-Q| of the actor's actions in one ``SACLoss`` output, recovered from what it returns:
    ``loss_actor = alpha * mean(log pi) - mean(min Q)`` and ``entropy = -mean(log pi)``."""
    return (-sac_out["alpha"] * sac_out["entropy"] - sac_out["loss_actor"]).detach().abs()


def make_discriminator(cfg: MADACConfig, obs_dim: int, n_agents: int, low, high, device="cpu") -> Discriminator:
    """The discriminator that ``cfg`` describes (centralised or per AUV, its width and depth)."""
    return Discriminator(obs_dim, n_agents, low, high, mode=cfg.discriminator, hidden=cfg.disc_hidden,
                         depth=cfg.disc_depth, obs_scale=cfg.obs_scale, use_spectral_norm=cfg.use_spectral_norm,
                         absorbing_scale=cfg.absorbing_scale, device=device)


class MADAC(MultiAgentSAC):
    """Multi-agent SAC whose reward is the discriminator's, plus the discriminator."""

    def __init__(self, cfg: MADACConfig, obs_dim: int, n_agents: int, low, high, device="cpu"):
        self.SHARE_CRITIC_DEFAULT = cfg.discriminator == "centralized"
        super().__init__(cfg, obs_dim, n_agents, low, high, device=device)
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.disc = make_discriminator(cfg, obs_dim, n_agents, low, high, device=device)
        self.optimizers["opt_discriminator"] = torch.optim.Adam(self.disc.parameters(),
                                                                lr=cfg.lr_discriminator or cfg.lr)
        self.action_to_unit = action_normaliser(low, high).to(device)  # [low, high] -> [-1, 1], for BC
        self.absorbing_rows = AbsorbingRows(cfg.absorbing, cfg.absorbing_share, cfg.gamma, obs_dim, n_agents,
                                            self.absorbing_action).to(device)

    @property
    def ALGO(self) -> str:  # noqa: N802 - the class attribute of MultiAgentSAC, per instance here
        return "madac" if self.cfg.discriminator == "centralized" else "maidac"

    def checkpoint_modules(self) -> dict:
        return {**super().checkpoint_modules(), "discriminator": self.disc, "absorbing_rows": self.absorbing_rows}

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

    def update_discriminator(self, policy: TensorDictBase, expert: TensorDictBase) -> dict[str, torch.Tensor]:
        out = discriminator_loss(self.disc, expert, policy, self.cfg.gp_weight)
        check_finite({"discriminator loss": out["loss"]}, self.n_updates)
        self.absorbing_rows.record(policy, out)
        out.pop("policy_logits")
        opt = self.optimizers["opt_discriminator"]
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()
        return {f"disc_{k}": v.detach() for k, v in out.items()}  # tensors: no host round-trip until logged

    def bc_loss(self, expert: TensorDictBase) -> torch.Tensor:
        """Negative log-likelihood of the expert actions under the actor, per AUV and step
        (:func:`~fisher_rl.algos.common.actor_nll`; absorbing rows carry no expert action and are left out)."""
        return actor_nll(self.actor, self.action_to_unit, expert)

    def bc_weight_now(self) -> float:
        """``bc_weight`` after ``n_updates`` SAC updates (linear decay over ``bc_decay_updates``)."""
        cfg = self.cfg
        if cfg.bc_decay_updates == 0:
            return cfg.bc_weight
        return cfg.bc_weight * max(0.0, 1.0 - self.n_updates / cfg.bc_decay_updates)

    def pretrain(self) -> dict[str, float]:
        """``bc_pretrain_updates`` actor-only BC steps on batches of the expert buffer (``self.expert``)."""
        expert = self.expert
        opt, out = self.optimizers["opt_actor"], {}
        steps = range(self.cfg.bc_pretrain_updates)
        if self.cfg.progress and self.cfg.bc_pretrain_updates:
            from tqdm.auto import tqdm

            steps = tqdm(steps, desc="BC pretraining", unit="update", dynamic_ncols=True, leave=False)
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

    def update(self, batch: TensorDictBase, expert=None) -> dict[str, float]:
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


def expert_for_env(expert_td: TensorDictBase, n_agents: int, obs_dim: int, n_experts: int | None) -> TensorDictBase:
    """The first ``n_experts`` episodes of ``expert_td`` (all for None), refused with one line when
    their observations are not the env's ``[n_agents, obs_dim]`` (another N or observation layout)."""
    if n_experts is not None:
        expert_td = select_expert_episodes(expert_td, n_experts)
    e_obs = expert_td.get(OBS_KEY)
    if tuple(e_obs.shape[1:]) != (n_agents, obs_dim):
        raise ValueError(f"expert observations have shape {list(e_obs.shape[1:])} per step, the env's are "
                         f"{[n_agents, obs_dim]}: the expert file is for another N or observation layout")
    return expert_td


def select_expert_episodes(td: TensorDictBase, n: int) -> TensorDictBase:
    """The steps of the first ``n`` episodes (by id) of a flat TED dataset."""
    if n < 1:
        raise ValueError(f"n_experts must be >= 1, got {n}")
    ep = td.get("episode").reshape(-1)
    ids = torch.unique(ep)
    if n > len(ids):
        raise ValueError(f"{n} expert episodes requested but the dataset holds {len(ids)}")
    return td[torch.isin(ep, ids[:n])]


@restores_torch_threads
def train_madac(cfg, env, expert_td: TensorDictBase, *, seed: int = 0, out_dir=None, n_experts: int | None = None,
                normalise: Callable | None = None, eval_env=None, validation=None, logger=None, resume=None,
                extra: dict | None = None) -> tuple[MADAC, dict]:
    """Train MADAC on ``env`` (a ``TrackingEnv``) from expert transitions ``expert_td``.

    ``normalise(ret)`` maps a mean-over-AUVs env return to its expert-normalised value;
    ``out_dir`` receives ``checkpoint.pt`` (periodic and final) and ``metrics.json``; ``resume``
    a checkpoint to continue from. Returns the trained :class:`MADAC` and a metrics dict.
    """
    cfg = config_from(MADACConfig, cfg)
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(seed)
    n_agents, obs_dim = env.n_agents, env.obs_dim
    expert_td = expert_for_env(expert_td, n_agents, obs_dim, n_experts)
    agent = MADAC(cfg, obs_dim, n_agents, env._act_low, env._act_high, device=env.device)
    expert_rb = load_transitions(absorbing_transitions(expert_td.reshape(-1), agent.absorbing_action),
                                 batch_size=cfg.batch_size, device=env.device)
    n_read = int(torch.unique(expert_td.get("episode")).numel()) if "episode" in expert_td.keys() else None
    metrics = train_off_policy(agent, env, expert=expert_rb, seed=seed, out_dir=out_dir, normalise=normalise,
                               eval_env=eval_env, validation=validation, logger=logger, resume=resume,
                               extra={"n_experts": n_experts, **(extra or {})},
                               postfix_keys=(("disc_accuracy", "d_acc"),),
                               budget_counts={"expert_episodes": n_read if n_read is not None else (n_experts or 0),
                                              "expert_frames": int(expert_td.numel())})
    return agent, metrics


def discriminator_from_checkpoint(path, env) -> Discriminator:
    """The trained discriminator of the MADAC / MAIDAC checkpoint ``path``, for ``env`` (checked
    against it), in eval mode: what scores offline episodes for stage 2 without a reward."""
    from .registry import check_provenance, read_checkpoint

    state = read_checkpoint(path)
    check_provenance(path, state["extra"], algo=("madac", "maidac"), env=env)
    cfg = MADACConfig(**state["extra"]["config"])
    disc = make_discriminator(cfg, env.obs_dim, env.n_agents, env._act_low.cpu(), env._act_high.cpu())
    disc.load_state_dict(state["modules"]["discriminator"])
    return disc.eval()


@register_policy_loader("madac", "maidac")
def policy_from_checkpoint(state: dict, env):
    """The trained actor of a MADAC / MAIDAC checkpoint, for ``env``."""
    cfg = MADACConfig(**state["extra"]["config"])
    agent = MADAC(cfg, env.obs_dim, env.n_agents, env._act_low, env._act_high, device=env.device)
    load_actor_weights(agent, state["modules"])
    return agent.actor
