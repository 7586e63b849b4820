"""Pieces every multi-AUV algorithm shares (TorchRL-native, CTDE).

* :func:`make_actor`: a per-AUV tanh-Gaussian policy (``MultiAgentMLP``, ``centralized=False``)
  reading ``("agents", "observation")`` and writing ``("agents", "action")`` within the env's
  bounds (``ProbabilisticActor`` + ``TanhNormal``).
* :func:`actor_nll`: the negative log-likelihood of given actions under such an actor (behaviour
  cloning, and MADAC's optional BC term).
* :func:`make_critic`: a centralised Q critic (``MultiAgentMLP``, ``centralized=True``) over the
  concatenated observations (+ absorbing flags) and actions of all AUVs, one value per AUV in
  ``("agents", "state_action_value")``.
* :func:`make_sac_loss`: TorchRL ``SACLoss`` (twin critics) with the nested multi-agent keys,
  plus its ``SoftUpdate``; :func:`expand_done_to_agents` copies the root done flags ``[B, 1]``
  to ``("next", "agents", ...)`` ``[B, N, 1]``, which the loss reads.
* :func:`check_finite`: the NaN guard (a non-finite loss stops the run before any optimiser steps).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import (
    Bounded,
    Composite,
)
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate

__all__ = [
    "OBS_KEY",
    "OWN_VELOCITY_KEY",
    "PERTURBED_KEY",
    "ACTION_KEY",
    "ABSORBING_KEY",
    "REWARD_KEY",
    "DONE_KEY",
    "TERMINATED_KEY",
    "VALUE_KEY",
    "Affine",
    "make_actor",
    "actor_nll",
    "make_critic",
    "make_sac_loss",
    "expand_done_to_agents",
    "episode_start_mask",
    "NonFiniteLossError",
    "check_finite",
]

OBS_KEY = ("agents", "observation")
# body velocity [u, v, r] beside the observation (not part of eq. 10)
OWN_VELOCITY_KEY = ("agents", "velocity")
PERTURBED_KEY = "perturbed"  # [.., 1] bool in burst-noise datasets: the step's action was perturbed
ACTION_KEY = ("agents", "action")
ABSORBING_KEY = ("agents", "absorbing")  # [B, N, 1] float: 1 in DAC's absorbing state
REWARD_KEY = ("agents", "reward")
DONE_KEY = ("agents", "done")
TERMINATED_KEY = ("agents", "terminated")
VALUE_KEY = ("agents", "state_action_value")


# --------------------------------------------------------------------------- networks
class Affine(nn.Module):
    """``x * scale + shift`` with fixed (saved) buffers: the inputs' fixed normalisation."""

    def __init__(self, scale, shift=0.0):
        super().__init__()
        scale = torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.clone())
        self.register_buffer(
            "shift", torch.as_tensor(shift, dtype=torch.float32).expand_as(scale).clone()
        )

    def forward(self, x):
        return x * self.scale + self.shift


def action_normaliser(low: torch.Tensor, high: torch.Tensor) -> Affine:
    """Maps the action box ``[low, high]`` onto ``[-1, 1]``."""
    half = (high - low) / 2.0
    return Affine(1.0 / half, -(low + half) / half)


def make_actor(
    obs_dim: int,
    n_agents: int,
    low: torch.Tensor,
    high: torch.Tensor,
    *,
    hidden: int = 256,
    depth: int = 2,
    share_params: bool = True,
    obs_scale: float = 1.0,
    return_log_prob: bool = False,
    device="cpu",
) -> ProbabilisticActor:
    """Per-AUV ``TanhNormal`` policy: ``("agents", "observation")`` ``[B, N, obs]`` ->
    ``("agents", "action")`` ``[B, N, 2]`` in ``[low, high]`` (``low``/``high``: ``[2]``).

    ``share_params=True`` gives every AUV the same network (homogeneous AUVs); each AUV only
    sees its own observation (``centralized=False``), so execution is decentralised.
    ``return_log_prob=True`` also writes ``("agents", "action_log_prob")`` ``[B, N]`` (what an
    on-policy loss such as PPO needs from the collected batch).
    """
    low = torch.as_tensor(low, dtype=torch.float32, device=device)
    high = torch.as_tensor(high, dtype=torch.float32, device=device)
    act_dim = low.numel()
    net = nn.Sequential(
        Affine(torch.full((obs_dim,), float(obs_scale))),
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * act_dim,
            n_agents=n_agents,
            centralized=False,
            share_params=share_params,
            depth=depth,
            num_cells=hidden,
            activation_class=nn.ReLU,
            device=device,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    ).to(device)
    module = TensorDictModule(
        net, in_keys=[OBS_KEY], out_keys=[("agents", "loc"), ("agents", "scale")]
    )
    spec = Bounded(
        low=low.expand(n_agents, act_dim),
        high=high.expand(n_agents, act_dim),
        shape=(n_agents, act_dim),
        device=device,
    )
    return ProbabilisticActor(
        module,
        in_keys=[("agents", "loc"), ("agents", "scale")],
        out_keys=[ACTION_KEY],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=return_log_prob,
    )


def actor_nll(actor, to_unit: nn.Module, td: TensorDictBase) -> torch.Tensor:
    """Negative log-likelihood of ``td``'s actions under the tanh-Gaussian ``actor``, per AUV and
    step, averaged over the rows that are not absorbing (all rows without an absorbing flag).

    Computed in the Gaussian's pre-tanh space, ``u = atanh(a normalised)`` (clamped inside
    ``(-1, 1)``, so saturated expert actions stay finite): the tanh Jacobian does not depend on the
    parameters, so the gradient is that of the TanhNormal's NLL."""
    dist = actor[0](td.select(OBS_KEY))
    loc, scale = dist.get(("agents", "loc")), dist.get(("agents", "scale"))
    u = torch.atanh(to_unit(td.get(ACTION_KEY)).clamp(-1 + 1e-4, 1 - 1e-4))
    nll = -torch.distributions.Normal(loc, scale).log_prob(u).sum(-1)  # [B, N]
    absorbing = td.get(ABSORBING_KEY, None)
    real = torch.ones_like(nll) if absorbing is None else 1.0 - absorbing.squeeze(-1)
    return (nll * real).sum() / real.sum().clamp_min(1.0)


class _JointQ(nn.Module):
    """``Q_i(o_1..o_N, f_1..f_N, a_1..a_N)`` for every AUV i: a centralised MultiAgentMLP over the
    concatenated per-AUV ``[o_i * scale, f_i, a_i normalised]``."""

    def __init__(
        self, obs_dim, act_dim, n_agents, hidden, depth, share_params, obs_scale, low, high, device
    ):
        super().__init__()
        self.obs = Affine(torch.full((obs_dim,), float(obs_scale)))
        self.act = action_normaliser(low, high)
        self.mlp = MultiAgentMLP(
            n_agent_inputs=obs_dim + 1 + act_dim,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralized=True,
            share_params=share_params,
            depth=depth,
            num_cells=hidden,
            activation_class=nn.ReLU,
            device=device,
        )

    def forward(self, obs, absorbing, action):
        return self.mlp(torch.cat((self.obs(obs), absorbing, self.act(action)), dim=-1))


def make_critic(
    obs_dim: int,
    n_agents: int,
    low: torch.Tensor,
    high: torch.Tensor,
    *,
    hidden: int = 256,
    depth: int = 2,
    share_params: bool = False,
    obs_scale: float = 1.0,
    device="cpu",
) -> TensorDictModule:
    """Centralised Q critic (CTDE). Reads ``("agents", "observation" | "absorbing" | "action")``,
    writes ``("agents", "state_action_value")`` ``[B, N, 1]``.

    ``share_params=False`` gives each AUV its own centralised head (MADDPG-style, needed when
    AUVs get different rewards); ``True`` is one joint Q copied to every AUV.
    """
    low = torch.as_tensor(low, dtype=torch.float32, device=device)
    high = torch.as_tensor(high, dtype=torch.float32, device=device)
    net = _JointQ(
        obs_dim, low.numel(), n_agents, hidden, depth, share_params, obs_scale, low, high, device
    ).to(device)
    return TensorDictModule(net, in_keys=[OBS_KEY, ABSORBING_KEY, ACTION_KEY], out_keys=[VALUE_KEY])


def make_sac_loss(
    actor: ProbabilisticActor, critic: TensorDictModule, cfg
) -> tuple[SACLoss, SoftUpdate]:
    """TorchRL ``SACLoss`` (2 Q nets, TD(0) with ``cfg.gamma``, learned alpha) on the nested keys,
    and the ``SoftUpdate`` (``cfg.tau``) of its target critics.

    The batch must hold ``("next", "agents", "reward" | "done" | "terminated")`` ``[B, N, 1]``
    (:func:`expand_done_to_agents` makes the flags). The target entropy is ``-2`` per AUV.
    ``cfg.deactivate_vmap`` (default False) runs the twin Q nets in a loop, not ``torch.vmap``.
    """
    target_entropy = getattr(cfg, "target_entropy", "auto")
    if target_entropy == "auto":  # -dim(a_i): SACLoss's own "auto" would count all AUVs' actions
        spec = actor.spec
        spec = spec[ACTION_KEY] if isinstance(spec, Composite) else spec
        target_entropy = -float(spec.shape[-1])
    loss = SACLoss(
        actor,
        critic,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=getattr(cfg, "alpha_init", 1.0),
        target_entropy=target_entropy,
        deactivate_vmap=bool(getattr(cfg, "deactivate_vmap", False)),
    )
    loss.set_keys(
        action=ACTION_KEY,
        state_action_value=VALUE_KEY,
        reward=REWARD_KEY,
        done=DONE_KEY,
        terminated=TERMINATED_KEY,
    )
    loss.make_value_estimator(gamma=cfg.gamma)
    return loss, SoftUpdate(loss, tau=getattr(cfg, "tau", 0.005))


def expand_done_to_agents(td: TensorDictBase, n_agents: int | None = None) -> TensorDictBase:
    """Copy the root ``("next", "done" | "terminated" | "truncated")`` ``[*B, 1]`` into
    ``("next", "agents", ...)`` ``[*B, N, 1]`` (in place; returns ``td``)."""
    nxt = td.get("next")
    n = n_agents or nxt.get(OBS_KEY).shape[-2]
    for name in ("done", "terminated", "truncated"):
        flag = nxt.get(name, None)
        if flag is None:
            continue
        nxt.set(("agents", name), flag.unsqueeze(-2).expand(*flag.shape[:-1], n, 1).clone())
    return td


def episode_start_mask(td: TensorDictBase, e: int) -> torch.Tensor | None:
    """``[e]`` True where the env of a batch of ``e`` has just been reset, read from ``"is_init"``
    (TorchRL's ``InitTracker``), else ``"step_count"`` or the ``TrackingEnv``'s ``"time"`` being 0;
    None when the tensordict holds none of them.  For policies that keep per-env state."""
    for key in ("is_init", "step_count", "time"):
        v = td.get(key, None)
        if v is not None:
            v = v.reshape(e, -1)[:, 0]
            return v.bool() if key == "is_init" else v <= 0
    return None


# --------------------------------------------------------------------------- NaN guard
class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; training stops and the last good checkpoint is kept."""


def check_finite(losses: Mapping[str, torch.Tensor], step: int) -> None:
    """Raise :class:`NonFiniteLossError` naming the update ``step`` and the first loss in
    ``losses`` (``{name: scalar tensor}``) that is not finite.  Call before ``backward()`` so
    no optimiser ever steps on a NaN. The check is one host round-trip per call, whatever the
    number of losses (one per optimiser phase of an update: MADAC has two, D and SAC)."""
    values = [
        value.detach() if torch.is_tensor(value) else torch.as_tensor(value)
        for value in losses.values()
    ]
    if not values or bool(torch.stack([torch.isfinite(v).all() for v in values]).all()):
        return
    for name, v in zip(losses, values, strict=True):
        if not bool(torch.isfinite(v).all()):
            raise NonFiniteLossError(
                f"update {step}: {name} is {float(v.float().mean())} (not finite); "
                "stopped, the last checkpoint is kept"
            )
