"""GAIL + PPO, the on-policy baseline of FISHER stage 1 (docs/references.md §4.4, §6).

ikostrikov's pytorch-a2c-ppo-acktr-gail (the paper's footnote 1) in the centralised
multi-agent setting, with TorchRL parts:

* per-AUV tanh-Gaussian actors (``common.make_actor`` with ``return_log_prob=True``), executed
  on each AUV's own observation;
* a centralised state-value critic (``MultiAgentMLP(centralized=True)`` over all AUVs'
  observations, one value per AUV in ``("agents", "state_value")``);
* a centralised discriminator (``discriminator.Discriminator``, 2 x 100 tanh, no spectral norm,
  BCE with logits + ``gp_weight`` (10) x gradient penalty), trained once per rollout for
  ``disc_epochs`` passes over the rollout against expert samples;
* the rollout's rewards relabelled with ``log D - log(1 - D)`` (the logit,
  ``discriminator.policy_reward``) and divided by a running std of the discounted return
  (:class:`ReturnScaler`, ikostrikov's ``ret_rms``), then TorchRL ``GAE`` (gamma 0.99,
  lambda 0.95) and ``MAPPOLoss`` (``ClipPPOLoss`` with clipped value loss, 0.2) for
  ``ppo_epochs`` x ``num_minibatches`` Adam steps.

The env reward is never used for learning, only logged per AUV (and expert-normalised). It trains
on-policy on the one :class:`~fisher_rl.train.trainer.Trainer`: a TorchRL ``Collector`` of the
experiment's ``frames_per_batch`` frames (all envs together) per PPO iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MultiAgentMLP
from torchrl.objectives.multiagent import MAPPOLoss
from torchrl.objectives.value import GAE

from ..choices import DiscriminatorMode
from ..data import load_transitions
from .common import (
    ACTION_KEY,
    DONE_KEY,
    OBS_KEY,
    REWARD_KEY,
    TERMINATED_KEY,
    Affine,
    check_finite,
    expand_done_to_agents,
    make_actor,
)
from .discriminator import BAD_DISCRIMINATOR, Discriminator, discriminator_loss
from .learner import AgentSpecs, AlgorithmConfig, Learner
from .registry import (
    load_actor_weights,
    register_policy_loader,
)

__all__ = [
    "GAILConfig",
    "GAIL",
    "ReturnScaler",
    "policy_from_checkpoint",
    "ROLLOUT_KEYS",
    "STATE_VALUE_KEY",
    "LOG_PROB_KEY",
    "ADVANTAGE_KEY",
    "VALUE_TARGET_KEY",
]

STATE_VALUE_KEY = ("agents", "state_value")
LOG_PROB_KEY = ("agents", "action_log_prob")
ADVANTAGE_KEY = ("agents", "advantage")
VALUE_TARGET_KEY = ("agents", "value_target")
ROLLOUT_KEYS = (
    OBS_KEY,
    ACTION_KEY,
    LOG_PROB_KEY,
    ("next", *OBS_KEY),
    ("next", *REWARD_KEY),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


@dataclass
class GAILConfig(AlgorithmConfig):
    """Hyperparameters of GAIL + PPO (defaults: ikostrikov's MuJoCo GAIL settings,
    docs/references.md §6); the frames per PPO iteration are the experiment's
    ``frames_per_batch`` (2048 by default)."""

    # PPO
    lr: float = 3e-4  # actor and critic (one Adam, eps 1e-5)
    hidden: int = 64  # actor and critic width
    depth: int = 2
    ppo_epochs: int = 10
    num_minibatches: int = 32  # minibatches per epoch (2048 / 32 = 64 frames each)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2  # ratio clip, also the value-clip radius when clip_value
    clip_value: bool = True
    entropy_coeff: float = 0.0  # 0: no entropy term (TanhNormal has no closed form)
    critic_coeff: float = 0.25  # x squared error = ikostrikov's value_loss_coef 0.5 x its 0.5 * MSE
    max_grad_norm: float = 0.5  # over actor + critic together (0: no clipping)
    normalize_advantage: bool = True  # standardised over the whole rollout (per AUV), as ikostrikov
    # discriminator
    # one D over all AUVs (the baseline); decentralized: one per AUV
    discriminator: DiscriminatorMode = DiscriminatorMode.centralized
    disc_hidden: int = 100
    disc_depth: int = 2
    lr_discriminator: float = 1e-3  # ikostrikov: Adam's default
    gp_weight: float = 10.0  # gradient-penalty factor (ikostrikov: 10)
    use_spectral_norm: bool = False
    disc_batch_size: int = 128  # policy and expert samples per discriminator step
    disc_epochs: int = 5  # passes over the rollout per iteration
    disc_warmup_iterations: int = 10  # the first iterations train D for disc_warmup_epochs instead
    disc_warmup_epochs: int = 100
    reward_scaling: bool = True  # divide the reward by the running std of its discounted return
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    share_critic_params: bool = True  # one joint value copied to every AUV (they share D's score)
    obs_scale: float = 0.05  # fixed input scaling of observations (as MADAC)

    @classmethod
    def associated_class(cls) -> type[GAIL]:
        return GAIL

    def __post_init__(self) -> None:
        self.discriminator = DiscriminatorMode.coerce(
            self.discriminator, "discriminator", BAD_DISCRIMINATOR
        )
        for name in (
            "lr",
            "hidden",
            "ppo_epochs",
            "num_minibatches",
            "disc_hidden",
            "lr_discriminator",
            "disc_batch_size",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "entropy_coeff",
            "critic_coeff",
            "max_grad_norm",
            "gp_weight",
            "disc_epochs",
            "disc_warmup_iterations",
            "disc_warmup_epochs",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise ValueError(
                "gamma must be in (0, 1] and gae_lambda in [0, 1], got "
                f"{self.gamma}, {self.gae_lambda}"
            )
        if not 0 < self.clip_epsilon < 1:
            raise ValueError(f"clip_epsilon must be in (0, 1), got {self.clip_epsilon}")


# --------------------------------------------------------------------------- reward scaling
class ReturnScaler(nn.Module):
    """ikostrikov's GAIL reward scaling: ``r_t / sqrt(Var[G] + eps)`` with the running
    discounted return ``G_t = gamma * G_{t-1} * (1 - done_{t-1}) + r_t`` per env and AUV.

    ``Var[G]`` is a running (parallel-algorithm) variance of every ``G_t`` seen so far, as in
    baselines' ``RunningMeanStd`` (count starts at 1e-4, variance at 1). One difference: the
    statistics are updated once per rollout, with all its returns, before the rollout is
    scaled, instead of step by step. The reward is only divided, not centred.
    """

    def __init__(self, gamma: float, eps: float = 1e-8):
        super().__init__()
        self.gamma, self.eps = float(gamma), float(eps)
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        # the discounted returns of the episodes in flight [num_envs, N]
        # (saved: a resume continues them)
        self.register_buffer("ret", torch.zeros(0))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        ret = state_dict.get(prefix + "ret")
        if ret is not None:  # sized by the first rollout
            self.ret = torch.zeros_like(ret)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().double().flatten()
        b_mean, b_var, b_count = x.mean(), x.var(unbiased=False), x.numel()
        delta = b_mean - self.mean
        tot = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta.pow(2) * self.count * b_count / tot
        self.mean.copy_(self.mean + delta * b_count / tot)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var + self.eps)

    @torch.no_grad()
    def forward(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """``reward`` ``[E, T, N, 1]`` and root ``done`` ``[E, T, 1]`` of one rollout -> the
        scaled reward (same shape); the returns carry over to the next rollout."""
        r = reward.squeeze(-1)
        e, t, n = r.shape
        if self.ret.shape != (e, n):
            self.ret = r.new_zeros(e, n)
        keep = (~done.reshape(e, t, 1).bool()).to(r.dtype)
        returns = torch.empty_like(r)
        g = self.ret
        for k in range(t):  # a loop over time steps only
            g = g * self.gamma + r[:, k]
            returns[:, k] = g
            g = g * keep[:, k]
        self.ret = g
        self.update(returns)
        return reward / self.std.to(reward.dtype)

    def reset(self) -> None:
        self.ret = self.ret.new_zeros(0)


# --------------------------------------------------------------------------- agent
def make_value_critic(
    obs_dim: int,
    n_agents: int,
    *,
    hidden: int = 64,
    depth: int = 2,
    share_params: bool = True,
    obs_scale: float = 1.0,
    device="cpu",
) -> TensorDictModule:
    """Centralised state value (CTDE): ``("agents", "observation")`` of all AUVs ->
    ``("agents", "state_value")`` ``[B, N, 1]``."""
    net = nn.Sequential(
        Affine(torch.full((obs_dim,), float(obs_scale))),
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralized=True,
            share_params=share_params,
            depth=depth,
            num_cells=hidden,
            activation_class=nn.ReLU,
            device=device,
        ),
    ).to(device)
    return TensorDictModule(net, in_keys=[OBS_KEY], out_keys=[STATE_VALUE_KEY])


class GAIL(Learner):
    """Networks, losses and optimisers of GAIL + PPO, and its two update phases.

    ``experts``: the demonstrations' flat transitions, the discriminator's expert samples."""

    ALGO = "gail"
    SOURCE = "on_policy"
    EXPERTS = True
    ROLLOUT_KEYS = ROLLOUT_KEYS  # what the collected batch carries into the update
    PROGRESS_KEYS = (("disc_accuracy", "d_acc"),)

    def __init__(
        self,
        cfg: GAILConfig,
        specs: AgentSpecs,
        experiment=None,
        *,
        experts: TensorDictBase | None = None,
    ):
        super().__init__()
        self.cfg, self.specs = cfg, specs
        frames = getattr(experiment, "frames_per_batch", None)
        if frames is not None and cfg.num_minibatches > frames:
            raise ValueError(
                f"num_minibatches ({cfg.num_minibatches}) exceeds the experiment's "
                f"frames_per_batch ({frames})"
            )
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
            obs_dim,
            n_agents,
            low,
            high,
            share_params=cfg.share_actor_params,
            return_log_prob=True,
            **kw,
        )
        self.critic = make_value_critic(
            obs_dim, n_agents, share_params=cfg.share_critic_params, **kw
        )
        self.loss = MAPPOLoss(
            self.actor,
            self.critic,
            clip_epsilon=cfg.clip_epsilon,
            clip_value=cfg.clip_value,
            entropy_bonus=cfg.entropy_coeff > 0,
            entropy_coeff=cfg.entropy_coeff,
            critic_coeff=cfg.critic_coeff,
            loss_critic_type="l2",
            normalize_advantage=False,  # done once over the rollout, below
        )
        keys = {
            "advantage": ADVANTAGE_KEY,
            "value_target": VALUE_TARGET_KEY,
            "value": STATE_VALUE_KEY,
            "reward": REWARD_KEY,
            "done": DONE_KEY,
            "terminated": TERMINATED_KEY,
        }
        self.loss.set_keys(action=ACTION_KEY, sample_log_prob=LOG_PROB_KEY, **keys)
        # GAE over the rollout [num_envs, T] (time = dim 1), on per-AUV rewards and flags
        self.gae = GAE(
            gamma=cfg.gamma,
            lmbda=cfg.gae_lambda,
            value_network=self.critic,
            time_dim=1,
            deactivate_vmap=True,
        )
        self.gae.set_keys(**keys)
        self.disc = Discriminator(
            obs_dim,
            n_agents,
            low,
            high,
            mode=cfg.discriminator,
            hidden=cfg.disc_hidden,
            depth=cfg.disc_depth,
            obs_scale=cfg.obs_scale,
            use_spectral_norm=cfg.use_spectral_norm,
            device=device,
        )
        self.reward_scaler = ReturnScaler(cfg.gamma).to(device)
        self.params = [
            p for p in (*self.actor.parameters(), *self.critic.parameters()) if p.requires_grad
        ]
        self.optimizers = {
            "opt_ppo": torch.optim.Adam(self.params, lr=cfg.lr, eps=1e-5),
            "opt_discriminator": torch.optim.Adam(self.disc.parameters(), lr=cfg.lr_discriminator),
        }
        self.n_updates = 0  # PPO gradient steps
        self.register_buffer("iterations", torch.zeros((), dtype=torch.long))  # PPO iterations done
        # discriminator steps done
        self.register_buffer("disc_steps", torch.zeros((), dtype=torch.long))
        self.last_disc_reward = None
        self.expert = (
            None
            if experts is None
            else load_transitions(
                experts.reshape(-1).select(OBS_KEY, ACTION_KEY),
                batch_size=cfg.disc_batch_size,
                device=device,
            )
        )

    def checkpoint_modules(self) -> dict:
        """What a checkpoint stores (``loss`` holds actor and critic;
        ``progress`` the step counts)."""
        return {
            "loss": self.loss,
            "discriminator": self.disc,
            "reward_scaler": self.reward_scaler,
            "progress": _Buffers(self, ("iterations", "disc_steps")),
            **self.optimizers,
        }

    @property
    def n_disc_updates(self) -> int:
        return int(self.disc_steps)

    def metrics(self) -> dict:
        """What ``metrics.json`` adds about GAIL: its discriminator steps."""
        return {"disc_updates": self.n_disc_updates}

    def update(self, data: TensorDictBase) -> dict[str, float]:
        """One GAIL iteration on a collected rollout ``data`` ``[num_envs, T]``: the discriminator
        against expert samples (``self.expert``), the rewards relabelled, GAE, PPO."""
        epochs = (
            self.cfg.disc_warmup_epochs
            if int(self.iterations) < self.cfg.disc_warmup_iterations
            else self.cfg.disc_epochs
        )
        out = self.update_discriminator(data.reshape(-1), self.expert, epochs)
        self.last_disc_reward = self.relabel(data).squeeze(-1)
        out.update(self.update_policy(data))
        self.iterations += 1
        out["reward_std"] = float(self.reward_scaler.std)
        return out

    def step_signals(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        """The discriminator's (unscaled) reward of the last rollout, summed
        per episode in the log."""
        return {"disc_return": self.last_disc_reward}

    # -- discriminator
    def update_discriminator(self, policy: TensorDictBase, expert, epochs: int) -> dict[str, float]:
        """``epochs`` passes over the flat rollout ``policy`` in ``disc_batch_size`` chunks, each
        against a fresh expert sample (``expert``: a replay buffer or a TensorDict batch)."""
        opt = self.optimizers["opt_discriminator"]
        n = policy.shape[0]
        bs = min(self.cfg.disc_batch_size, n)
        out: dict[str, torch.Tensor] = {}
        for _ in range(epochs):
            for idx in torch.randperm(n, device=policy.device)[: n - n % bs].split(bs):
                exp = expert.sample() if hasattr(expert, "sample") else expert
                self.disc_steps += 1
                out = discriminator_loss(self.disc, exp, policy[idx], self.cfg.gp_weight)
                check_finite({"discriminator loss": out["loss"]}, self.n_disc_updates)
                opt.zero_grad(set_to_none=True)
                out["loss"].backward()
                opt.step()
        out.pop("policy_logits", None)
        return {f"disc_{k}": float(v.detach()) for k, v in out.items()}

    @torch.no_grad()
    def relabel(self, data: TensorDictBase) -> torch.Tensor:
        """Write the (scaled) discriminator reward into ``("next", "agents", "reward")`` of the
        rollout ``data`` ``[E, T]`` and expand the done flags per AUV; returns the unscaled
        reward ``[E, T, N, 1]``."""
        raw = self.disc.reward(data.reshape(-1)).reshape(*data.shape, -1, 1)
        rew = (
            self.reward_scaler(raw, data.get(("next", "done"))) if self.cfg.reward_scaling else raw
        )
        data.set(("next", *REWARD_KEY), rew)
        expand_done_to_agents(data)
        return raw

    # -- PPO
    @torch.no_grad()
    def advantages(self, data: TensorDictBase) -> TensorDictBase:
        """GAE on the relabelled rollout ``[E, T]``: writes ``("agents", "state_value" |
        "advantage" | "value_target")`` ``[E, T, N, 1]`` (advantage standardised per AUV over
        the rollout when ``normalize_advantage``)."""
        self.gae(data)
        if self.cfg.normalize_advantage:
            adv = data.get(ADVANTAGE_KEY)
            dims = tuple(range(adv.ndim - 2))  # over envs and time, not AUVs
            data.set(
                ADVANTAGE_KEY,
                (adv - adv.mean(dims, keepdim=True)) / (adv.std(dims, keepdim=True) + 1e-5),
            )
        return data

    def update_policy(self, data: TensorDictBase) -> dict[str, float]:
        """GAE, then ``ppo_epochs`` x ``num_minibatches`` clipped-PPO steps on the rollout."""
        self.advantages(data)
        flat = data.reshape(-1)
        n = flat.shape[0]
        mb = n // self.cfg.num_minibatches
        opt = self.optimizers["opt_ppo"]
        out = None
        for _ in range(self.cfg.ppo_epochs):
            for idx in torch.randperm(n, device=flat.device)[: mb * self.cfg.num_minibatches].split(
                mb
            ):
                self.n_updates += 1
                out = self.loss(flat[idx])
                losses = {
                    k: out[k]
                    for k in ("loss_objective", "loss_critic", "loss_entropy")
                    if k in out.keys()
                }
                check_finite(losses, self.n_updates)
                opt.zero_grad(set_to_none=True)
                sum(losses.values()).backward()
                if self.cfg.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(self.params, self.cfg.max_grad_norm)
                opt.step()
        keys = (
            "loss_objective",
            "loss_critic",
            "loss_entropy",
            "entropy",
            "clip_fraction",
            "kl_approx",
            "explained_variance",
            "ESS",
        )
        return {k: float(out[k].detach().float().mean()) for k in keys if k in out.keys()}


class _Buffers(nn.Module):
    """A checkpoint entry for some buffers of a module (their state_dict, loaded back in place)."""

    def __init__(self, owner: nn.Module, names):
        super().__init__()
        self._owner, self._names = [owner], tuple(names)

    def state_dict(self, *args, **kwargs):
        return {n: getattr(self._owner[0], n).clone() for n in self._names}

    def load_state_dict(self, state, strict: bool = True):
        for n in self._names:
            getattr(self._owner[0], n).copy_(state[n])


@register_policy_loader("gail")
def policy_from_checkpoint(state: dict, env):
    """The per-AUV actor of a GAIL checkpoint (deterministic under
    ``ExplorationType.DETERMINISTIC``: the TanhNormal's mode)."""
    agent = GAIL(GAILConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env))
    load_actor_weights(agent, state["modules"])
    return agent.actor.eval()
