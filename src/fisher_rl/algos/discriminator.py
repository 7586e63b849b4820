"""The DAC discriminator D(s, a) (Kostrikov et al. 2019), centralised or per AUV.

* **Centralised** (MADAC): one MLP over the concatenated ``[o_i, f_i, a_i]`` of all AUVs; its
  score is shared by every AUV (``[B, N, 1]``, equal along N).
* **Decentralised** (MAIDAC): one MLP per AUV on its own ``(o_i, f_i, a_i)``, evaluated as one
  batched op over a stack of per-AUV weights (:class:`GroupedLinear`), no Python loop over AUVs.

Both are ``tanh`` MLPs (2 x 256 by default) with spectral normalisation on every layer
(``torch.nn.utils.parametrizations.spectral_norm`` for the centralised layers; for the stacked
per-AUV weights :class:`BatchedSpectralNorm`, the same power iteration run per AUV, because
torch's version would normalise the flattened stack as one matrix). ``f_i`` is DAC's absorbing
flag: 1 in the absorbing state, whose observation is all zeros.

Loss: binary cross-entropy with logits (expert = 1, policy = 0) plus ``gp_weight`` x the
gradient penalty ``(||grad_x logit||_2 - 1)^2`` on random interpolates of expert and policy
inputs (one norm per sample: over all AUVs' inputs when centralised, per AUV otherwise).
Policy reward: ``log D - log(1 - D)``, which equals the logit (:func:`policy_reward`).

Absorbing states (:func:`absorbing_transitions`, :class:`AbsorbingRows`): a terminated episode
ends in DAC's absorbing state, whose rows are all alike (zero observation, flag 1, the absorbing
action). Where episodes are long and terminations rare, uniform replay shows the discriminator
and the critic almost none of them, and the logit there is extrapolated; ``AbsorbingRows`` sets
how much of every batch they are (``uniform``, ``share`` or ``occupancy``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torch.nn.utils import parametrize
from torch.nn.utils.parametrizations import spectral_norm

from ..choices import AbsorbingWeighting, DiscriminatorMode
from .common import (
    ABSORBING_KEY,
    ACTION_KEY,
    OBS_KEY,
    Affine,
    action_normaliser,
    expand_done_to_agents,
)

__all__ = [
    "BatchedSpectralNorm",
    "GroupedLinear",
    "Discriminator",
    "discriminator_loss",
    "policy_reward",
    "absorbing_transitions",
    "AbsorbingRows",
    "DISCRIMINATOR_MODES",
]

DISCRIMINATOR_MODES = DiscriminatorMode.values()
#: the one-line error of a bad mode built from Python (Hydra lists the values itself)
BAD_DISCRIMINATOR = "unknown discriminator {value!r}; expected one of {values}"


# --------------------------------------------------------------------------- layers
class BatchedSpectralNorm(nn.Module):
    """Spectral normalisation of a stack of matrices ``W [G, out, in]``, each by its own largest
    singular value (one power iteration per training forward, like torch's ``spectral_norm``)."""

    def __init__(self, weight: torch.Tensor, n_power_iterations: int = 1, eps: float = 1e-12):
        super().__init__()
        if weight.ndim != 3:
            raise ValueError(f"expected a weight [G, out, in], got {list(weight.shape)}")
        g, h, w = weight.shape
        self.n_power_iterations, self.eps = n_power_iterations, eps
        self.register_buffer("_u", F.normalize(weight.new_empty(g, h).normal_(), dim=-1, eps=eps))
        self.register_buffer("_v", F.normalize(weight.new_empty(g, w).normal_(), dim=-1, eps=eps))
        self._power_method(weight, 15)

    @torch.no_grad()
    def _power_method(self, weight: torch.Tensor, n: int) -> None:
        for _ in range(n):
            self._u.copy_(
                F.normalize(torch.einsum("goi,gi->go", weight, self._v), dim=-1, eps=self.eps)
            )
            self._v.copy_(
                F.normalize(torch.einsum("goi,go->gi", weight, self._u), dim=-1, eps=self.eps)
            )

    def forward(self, weight: torch.Tensor) -> torch.Tensor:
        if self.training:
            self._power_method(weight.detach(), self.n_power_iterations)
        u, v = self._u.clone(), self._v.clone()
        sigma = torch.einsum("go,goi,gi->g", u, weight, v)
        return weight / sigma.view(-1, 1, 1)


class GroupedLinear(nn.Module):
    """``G`` independent linear layers applied at once: ``x [..., G, in] -> [..., G, out]``."""

    def __init__(self, groups: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(groups, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(groups, out_features))
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default init, per group
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("...gi,goi->...go", x, self.weight) + self.bias


def _mlp(layer, in_dim: int, hidden: int, depth: int, sn) -> nn.Sequential:
    dims = [in_dim] + [hidden] * depth + [1]
    mods: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        mods.append(sn(layer(a, b)))
        if i < depth:
            mods.append(nn.Tanh())
    return nn.Sequential(*mods)


# --------------------------------------------------------------------------- discriminator
class Discriminator(nn.Module):
    """``D(s, a)`` as logits ``[B, N, 1]`` from ``obs [B, N, obs]``, ``absorbing [B, N, 1]`` and
    ``action [B, N, act]`` (observations scaled by ``obs_scale``, actions mapped to [-1, 1])."""

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        low,
        high,
        *,
        mode: str = "centralized",
        hidden: int = 256,
        depth: int = 2,
        obs_scale: float = 1.0,
        use_spectral_norm: bool = True,
        absorbing_scale: float = 1.0,
        device="cpu",
    ):
        super().__init__()
        if not absorbing_scale > 0:
            raise ValueError(f"absorbing_scale must be > 0, got {absorbing_scale}")
        # the absorbing flag's value in D's input (DAC's: 1). A Lipschitz D (spectral norm, gradient
        # penalty) can score the absorbing state only as far from the data's logits as it lies from
        # the data, so a flag of 1 among unit-scaled features pins its logit near theirs.
        self.absorbing_scale = float(absorbing_scale)
        mode = DiscriminatorMode.coerce(mode, "mode", BAD_DISCRIMINATOR)
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.mode, self.n_agents, self.obs_dim, self.act_dim = mode, n_agents, obs_dim, low.numel()
        self.in_dim = obs_dim + 1 + self.act_dim  # per AUV: observation, absorbing flag, action
        self.obs = Affine(torch.full((obs_dim,), float(obs_scale)))
        self.act = action_normaliser(low, high)
        if mode == "centralized":
            sn = spectral_norm if use_spectral_norm else (lambda m: m)
            self.net = _mlp(nn.Linear, n_agents * self.in_dim, hidden, depth, sn)
        else:

            def sn(m):
                if use_spectral_norm:
                    parametrize.register_parametrization(
                        m, "weight", BatchedSpectralNorm(m.weight.detach())
                    )
                return m

            self.net = _mlp(
                lambda a, b: GroupedLinear(n_agents, a, b), self.in_dim, hidden, depth, sn
            )
        self.to(device)

    @property
    def centralized(self) -> bool:
        return self.mode == "centralized"

    def inputs(
        self, obs: torch.Tensor, absorbing: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """The normalised per-AUV input ``x [B, N, in_dim]`` (what the gradient penalty sees)."""
        return torch.cat(
            (self.obs(obs), absorbing.to(obs.dtype) * self.absorbing_scale, self.act(action)),
            dim=-1,
        )

    def logits_of_inputs(self, x: torch.Tensor) -> torch.Tensor:
        if self.centralized:
            out = self.net(x.flatten(-2, -1))  # [B, 1]
            return out.unsqueeze(-2).expand(*x.shape[:-1], 1)
        return self.net(x)  # [B, N, 1]

    def forward(
        self, obs: torch.Tensor, absorbing: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        return self.logits_of_inputs(self.inputs(obs, absorbing, action))

    def logits(self, td: TensorDictBase) -> torch.Tensor:
        """Logits ``[B, N, 1]`` of a batch holding
        ``("agents", "observation" | "absorbing" | "action")`` (a missing
        absorbing flag counts as 0)."""
        obs = td.get(OBS_KEY)
        absorbing = td.get(ABSORBING_KEY, None)
        if absorbing is None:
            absorbing = obs.new_zeros(*obs.shape[:-1], 1)
        return self(obs, absorbing, td.get(ACTION_KEY))

    @torch.no_grad()
    def reward(self, td: TensorDictBase) -> torch.Tensor:
        """The policy reward ``log D - log(1 - D)`` ``[B, N, 1]`` of each (s, a) in ``td``."""
        return policy_reward(self.logits(td))


def policy_reward(logits: torch.Tensor) -> torch.Tensor:
    """``log D - log(1 - D)`` with ``D = sigmoid(logits)``, computed stably:
    ``log sigmoid(l) = -softplus(-l)`` and ``log(1 - sigmoid(l)) = -softplus(l)`` (= ``l``)."""
    return F.softplus(logits) - F.softplus(-logits)


def discriminator_loss(
    disc: Discriminator, expert: TensorDictBase, policy: TensorDictBase, gp_weight: float = 1.0
) -> dict[str, torch.Tensor]:
    """BCE-with-logits (expert 1, policy 0) + ``gp_weight`` x gradient penalty on interpolates.

    Returns ``loss`` (to backpropagate) and detached metrics: ``bce``, ``grad_penalty``,
    ``expert_accuracy`` (logit > 0), ``policy_accuracy`` (logit < 0), ``accuracy``,
    ``expert_logit``, ``policy_logit`` (means), and ``policy_logits`` (one per policy row and AUV,
    ``[B, N]``; one column when centralised).
    """

    def x_of(td):
        obs = td.get(OBS_KEY)
        ab = td.get(ABSORBING_KEY, None)
        return disc.inputs(
            obs, obs.new_zeros(*obs.shape[:-1], 1) if ab is None else ab, td.get(ACTION_KEY)
        )

    x_e, x_p = x_of(expert), x_of(policy)
    l_e, l_p = disc.logits_of_inputs(x_e), disc.logits_of_inputs(x_p)
    if disc.centralized:  # one score per sample: count it once, not N times
        l_e, l_p = l_e[..., :1, :], l_p[..., :1, :]
    bce = 0.5 * (
        F.binary_cross_entropy_with_logits(l_e, torch.ones_like(l_e))
        + F.binary_cross_entropy_with_logits(l_p, torch.zeros_like(l_p))
    )
    gp = torch.zeros((), device=x_e.device)
    if gp_weight > 0:
        n = min(x_e.shape[0], x_p.shape[0])
        xe, xp = x_e[:n].detach(), x_p[:n].detach()
        shape = (n, 1, 1) if disc.centralized else (n, xe.shape[-2], 1)
        alpha = torch.rand(shape, device=xe.device)
        x_i = (alpha * xe + (1 - alpha) * xp).requires_grad_(True)
        out = disc.logits_of_inputs(x_i)
        if disc.centralized:
            out = out[..., :1, :]
        (grad,) = torch.autograd.grad(out.sum(), x_i, create_graph=True)
        norm = grad.flatten(-2).norm(dim=-1) if disc.centralized else grad.norm(dim=-1)
        gp = (norm - 1.0).pow(2).mean()
    loss = bce + gp_weight * gp
    with torch.no_grad():
        acc_e = (l_e > 0).float().mean()
        acc_p = (l_p < 0).float().mean()
    return {
        "loss": loss,
        "bce": bce.detach(),
        "grad_penalty": gp.detach(),
        "expert_accuracy": acc_e,
        "policy_accuracy": acc_p,
        "accuracy": 0.5 * (acc_e + acc_p),
        "expert_logit": l_e.detach().mean(),
        "policy_logit": l_p.detach().mean(),
        "policy_logits": l_p.detach().squeeze(-1),
    }


# --------------------------------------------------------------------------- absorbing states
_TRANSITION_KEYS = (
    OBS_KEY,
    ACTION_KEY,
    ("next", *OBS_KEY),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


def absorbing_transitions(td: TensorDictBase, absorbing_action: torch.Tensor) -> TensorDictBase:
    """DAC's absorbing-state wrapping of flat transitions ``[T]`` (root flags ``[T, 1]``).

    Every transition gets ``("agents", "absorbing")`` = 0 (and the same under ``"next"``). A
    *terminated* transition ``(s, a, s')`` becomes ``(s, a, s_abs)`` with ``s_abs`` = zero
    observation + flag 1 and is no longer terminal (the value bootstraps from ``s_abs``); for
    each such transition one self-transition ``(s_abs, absorbing_action, s_abs)`` is appended,
    so the critic learns ``V(s_abs) = r(s_abs) / (1 - gamma)``. Truncated (time-limit)
    transitions are left as they are. Returns ``[T + n_terminated]`` transitions with only the
    training keys, root flags also expanded to ``("next", "agents", ...)`` ``[.., N, 1]``.
    """
    td = td.select(*_TRANSITION_KEYS, strict=False)
    t = td.shape[0]
    obs = td.get(OBS_KEY)
    n = obs.shape[-2]
    nxt = td.get("next")
    term = nxt.get("terminated", None)
    if term is None:
        term = torch.zeros(t, 1, dtype=torch.bool, device=obs.device)
    term = term.reshape(t)
    for name in ("done", "truncated"):
        if nxt.get(name, None) is None:
            nxt.set(name, torch.zeros(t, 1, dtype=torch.bool, device=obs.device))
    m3 = term.view(t, 1, 1)
    td.set(ABSORBING_KEY, obs.new_zeros(t, n, 1))
    nxt.set(OBS_KEY, nxt.get(OBS_KEY).masked_fill(m3, 0.0))
    nxt.set(ABSORBING_KEY, m3.expand(t, n, 1).to(obs.dtype))
    not_term = (~term).view(t, 1)
    nxt.set("terminated", nxt.get("terminated", torch.zeros_like(not_term)) & not_term)
    nxt.set("done", nxt.get("done") & not_term)
    k = int(term.sum())
    if k:
        shape_obs, flag = (k, n, obs.shape[-1]), obs.new_ones(k, n, 1)
        act = torch.as_tensor(absorbing_action, dtype=obs.dtype, device=obs.device).expand(k, n, -1)
        false = torch.zeros(k, 1, dtype=torch.bool, device=obs.device)
        loop = TensorDict(
            {
                OBS_KEY: obs.new_zeros(shape_obs),
                ABSORBING_KEY: flag,
                ACTION_KEY: act.clone(),
                "next": {
                    OBS_KEY: obs.new_zeros(shape_obs),
                    ABSORBING_KEY: flag.clone(),
                    "done": false,
                    "terminated": false.clone(),
                    "truncated": false.clone(),
                },
            },
            batch_size=[k],
            device=obs.device,
        )
        td = torch.cat([td, loop.select(*td.keys(True, True))], 0)
    return expand_done_to_agents(td, n)


class AbsorbingRows(nn.Module):
    """How many of every training batch's rows are DAC's absorbing row, and what the
    discriminator makes of them (the counts are buffers: a checkpoint resumes them exactly).

    * ``uniform`` (DAC's): the batch is left as the replay buffer drew it;
    * ``share``: the last ``round(share x B)`` rows of every batch are replaced by the absorbing
      row, whether or not an episode has terminated yet (the expert never does, so the row is
      always the policy's);
    * ``occupancy``: as many as the absorbing state's weight in the policy's discounted
      occupancy: each absorbing row in the buffer stands for the ``1 / (1 - gamma)`` steps the
      episode stays there, a live row for one, so the share is
      ``w n_abs / (w n_abs + n_live)`` with ``w = 1 / (1 - gamma)``.

    :meth:`count` is called on the rows the policy adds to the buffer; :meth:`diagnostics` gives,
    since its last call, the discriminator's mean logit on expert, live policy and absorbing rows of
    its batches, its accuracy, and the absorbing share of the buffer and of the batches.
    """

    def __init__(
        self,
        weighting: str,
        share: float,
        gamma: float,
        obs_dim: int,
        n_agents: int,
        absorbing_action: torch.Tensor,
    ):
        super().__init__()
        self.weighting = AbsorbingWeighting.coerce(weighting, "absorbing")
        if not 0.0 <= share < 1.0:
            raise ValueError(f"absorbing_share must be in [0, 1), got {share}")
        self.share, self.gamma, self.obs_dim, self.n_agents = (
            float(share),
            float(gamma),
            obs_dim,
            n_agents,
        )
        self.register_buffer(
            "action", torch.as_tensor(absorbing_action, dtype=torch.float32).clone()
        )
        # rows added to the buffer, and how many of them are absorbing
        self.register_buffer("buffer_rows", torch.zeros((), dtype=torch.long))
        self.register_buffer("buffer_absorbing", torch.zeros((), dtype=torch.long))
        # since the last diagnostics: D updates, policy rows, absorbing
        # rows; logit sums; accuracy sum
        self.register_buffer("sums", torch.zeros(7, dtype=torch.float64))

    def count(self, rows: TensorDictBase) -> None:
        """Count the rows the policy adds to the replay buffer (``rows``: ``[T]`` training rows)."""
        self.buffer_rows += rows.shape[0]
        self.buffer_absorbing += int(self.absorbing_mask(rows).sum())

    @staticmethod
    def absorbing_mask(rows: TensorDictBase) -> torch.Tensor:
        """``[B]`` True for the rows in the absorbing state."""
        return rows.get(ABSORBING_KEY)[..., 0, 0] > 0.5

    def batch_share(self) -> float:
        """The share of the next batch that :meth:`mix` makes absorbing."""
        if self.weighting == "share":
            return self.share
        if self.weighting == "occupancy":
            n_abs = float(self.buffer_absorbing)
            live = float(self.buffer_rows) - n_abs
            w = 1.0 / (1.0 - self.gamma) if self.gamma < 1 else float("inf")
            return (
                0.0 if n_abs == 0 else w * n_abs / (w * n_abs + live) if math.isfinite(w) else 1.0
            )
        return 0.0

    def mix(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch`` with its last ``round(batch_share() x B)`` rows made the
        absorbing row (in place)."""
        b = batch.shape[0]
        k = min(int(round(self.batch_share() * b)), b - 1)
        if k <= 0:
            return batch
        rows = batch[b - k :]
        zero_obs = torch.zeros(
            k, self.n_agents, self.obs_dim, dtype=self.action.dtype, device=self.action.device
        )
        flag = torch.ones(k, self.n_agents, 1, dtype=self.action.dtype, device=self.action.device)
        rows.set_(OBS_KEY, zero_obs)
        rows.set_(ABSORBING_KEY, flag)
        rows.set_(
            ACTION_KEY, self.action.expand(k, self.n_agents, -1).to(rows.get(ACTION_KEY).dtype)
        )
        nxt = rows.get("next")
        nxt.set_(OBS_KEY, zero_obs)
        nxt.set_(ABSORBING_KEY, flag)
        for name in ("done", "terminated", "truncated"):
            for key in (name, ("agents", name)):
                v = nxt.get(key, None)
                if v is not None:
                    nxt.set_(key, torch.zeros_like(v))
        batch[b - k :] = rows
        return batch

    @torch.no_grad()
    def record(self, policy: TensorDictBase, out: dict) -> None:
        """Add one discriminator update's batch (``policy``) and
        :func:`discriminator_loss` output."""
        logits = (
            out["policy_logits"].mean(-1) if out["policy_logits"].ndim > 1 else out["policy_logits"]
        )
        absorbing = self.absorbing_mask(policy)
        n_abs = absorbing.sum()
        live = (~absorbing).sum()
        self.sums += torch.stack(
            [
                torch.ones((), dtype=torch.float64, device=logits.device),
                live.double() + n_abs.double(),
                n_abs.double(),
                out["expert_logit"].double(),
                (logits * ~absorbing).sum().double() / live.clamp_min(1).double(),
                (logits * absorbing).sum().double(),
                out["accuracy"].double(),
            ]
        )

    @torch.no_grad()
    def diagnostics(self, disc: Discriminator) -> dict[str, float | None]:
        """What the discriminator made of the batches since the last call (and resets the sums);
        None where there was nothing to average (no update, no absorbing row in the batches)."""
        updates, rows, n_abs, expert, live, absorbing, acc = self.sums.tolist()
        self.sums.zero_()
        was_training = disc.training
        disc.eval()  # no power iteration: reading the logit leaves D as it is
        zero = torch.zeros(
            1, self.n_agents, self.obs_dim, dtype=self.action.dtype, device=self.action.device
        )
        flag = torch.ones(1, self.n_agents, 1, dtype=self.action.dtype, device=self.action.device)
        at_absorbing = float(disc(zero, flag, self.action.expand(1, self.n_agents, -1)).mean())
        disc.train(was_training)
        nan = None
        return {
            "disc_expert_logit": expert / updates if updates else nan,
            "disc_policy_logit": live / updates if updates else nan,
            "disc_absorbing_logit": at_absorbing,
            "disc_batch_absorbing_logit": absorbing / n_abs if n_abs else nan,
            "disc_accuracy": acc / updates if updates else nan,
            "disc_buffer_absorbing_share": float(self.buffer_absorbing)
            / max(1, int(self.buffer_rows)),
            "disc_batch_absorbing_share": n_abs / rows if rows else nan,
        }
