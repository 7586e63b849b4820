"""MAIGDT: multi-agent independent generalized decision transformer (FISHER stage 2,
docs/references.md §4.3).

One GDT per AUV (``share_params=True``: the same weights for every AUV), each reading only its own
observations and actions, trained offline by behaviour cloning of the dataset's actions; no reward
is used anywhere.  Per AUV and step ``t`` of a context of ``K`` steps:

* **Φ** (:class:`_PhiNet`), the anti-causal encoder that replaces return-to-go: it reads the
  ``2K - 1`` states of a training slice (the ``K`` context steps plus ``K - 1`` steps of
  look-ahead for the last one) *reversed* (future first) under a banded causal mask over the
  reversed order, so with one layer the token of ``s_t`` sees exactly ``s_t .. s_{t+K-1}``
  (deeper layers see further ahead, never back); its outputs at the ``K`` context steps are
  ``z_t`` (``z_dim``).  One pass over the slice replaces ``K`` passes over ``K``-step windows (the
  same receptive field with one layer, about a tenth of the work).  The states come from the
  dataset slice itself during training and from the expert trajectory chosen to condition on at
  execution, laid out exactly as a training slice.  ``phi_offset=1`` shifts Φ's view one step
  ahead (``s_{t+1} .. s_{t+K}``), so that ``z_t`` holds no copy of ``s_t`` and the action has to
  come from the AUV's own state and where the conditioning trajectory goes next.
* **the decision transformer** (:class:`_GDTNet`): tokens ``(z_t, s_t, a_t)`` for the ``K``
  context steps (``3K`` tokens), a learned per-step position embedding, a causal mask, and a
  ``tanh`` action head on the output of each ``s_t`` token (it has seen ``z_<=t, s_<=t, a_<t``).

Both are ``nn.TransformerEncoder`` stacks (pre-norm, GELU), wrapped as TorchRL
``MultiAgentNetBase`` networks so ``share_params=False`` gives per-AUV weights run in one
``vmap``.  The loss is TorchRL's ``DTLoss`` (MSE between predicted and dataset actions) on the
nested keys; Φ trains end-to-end through it.

:class:`~fisher_rl.algos.maigdt_policy.MAIGDTPolicy` runs the model in the env.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.optim.swa_utils import AveragedModel
from torchrl.modules.models.multiagent import MultiAgentNetBase
from torchrl.objectives import DTLoss

from ..choices import LRSchedule, ObsNorm, Sampling
from .common import ACTION_KEY, OBS_KEY, Affine, action_normaliser, check_finite
from .learner import AgentSpecs, AlgorithmConfig, Learner
from .maigdt_policy import MAIGDTPolicy
from .registry import check_provenance, register_policy_loader

__all__ = [
    "MAIGDTConfig",
    "MAIGDTModel",
    "MAIGDT",
    "MAIGDTPolicy",
    "ACTION_PRED_KEY",
    "ARCH_KEYS",
    "causal_mask",
    "banded_causal_mask",
    "sequence_batch",
    "check_arch",
    "model_from_state",
    "policy_from_checkpoint",
    "lr_factor",
]

ACTION_PRED_KEY = ("agents", "action_pred")

# vmap over per-AUV weights (share_params=False) has no batching rule for CPU flash attention yet
warnings.filterwarnings("ignore", message=".*batching rule for aten::_scaled_dot_product.*")

LR_SCHEDULES = LRSchedule.values()
SAMPLINGS = Sampling.values()
OBS_NORMS = ObsNorm.values()

#: the config fields that fix the networks' shapes (a checkpoint must match them all)
ARCH_KEYS = (
    "context",
    "embed",
    "n_layers",
    "n_heads",
    "phi_embed",
    "phi_layers",
    "z_dim",
    "share_params",
    "phi_offset",
    "own_velocity",
)
#: the number of inputs ``own_velocity`` adds to each AUV's state: its body velocity [u, v, r]
OWN_VELOCITY_DIM = 3


@dataclass
class MAIGDTConfig(AlgorithmConfig):
    """Hyperparameters of MAIGDT (docs/references.md §6: DT / bi-directional DT, CPU-sized); the
    learning-rate schedule runs over the experiment's ``updates``."""

    context: int = 20  # K
    embed: int = 64  # decision-transformer width (kzl: 128)
    n_layers: int = 2  # (kzl: 3)
    n_heads: int = 1
    phi_embed: int = 32  # Φ width (one pass over the 2K-1 states of a slice)
    phi_layers: int = 1
    z_dim: int = 16
    # z_t reads s_{t+o} .. s_{t+o+K-1}: 0 includes s_t itself, 1 the strict future only
    phi_offset: int = 0
    dropout: float = 0.1  # in the decision transformer (kzl: 0.1)
    # probability that an action token is blanked in training (its embedding zeroed, the position
    # kept): against the copycat shortcut a_t ~ a_{t-1}; 1.0 blanks them in execution too
    action_dropout: float = 0.0
    phi_dropout: float = 0.0  # in Φ
    share_params: bool = True  # one GDT for all (identical) AUVs
    obs_scale: float = 0.05  # fixed input scaling of observations (as MADAC's), with obs_norm=scale
    # scale: s * obs_scale; dataset: (s - mean) / std per feature, from the training data (saved in
    # the checkpoint), so that small features (relative velocities) are not scaled to ~0.03
    obs_norm: ObsNorm = ObsNorm.scale
    lr: float = 1e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 1000  # linear learning-rate warm-up (updates)
    # after the warm-up: constant | cosine (down to lr_min_ratio x lr at the last update)
    lr_schedule: LRSchedule = LRSchedule.cosine
    lr_min_ratio: float = 0.1
    # EMA of the weights that the policy and evaluations run (0: the raw weights)
    ema_decay: float = 0.999
    grad_clip: float = 0.25
    condition_episode: int | None = None  # expert episode to condition on (None: best return)
    # also train on every episode's mirror image about the x-axis (envs/mirror.py; our addition):
    # the simulator is port/starboard symmetric, so a CW episode mirrored is a CCW one
    mirror_augment: bool = False
    # also feed each AUV its own body velocity [u, v, r] (our addition): eq. 10's observation has
    # none, so the model must infer its own yaw rate from consecutive observations, and the expert's
    # yaw command depends on it (experiments/diagnose_maigdt.py: yaw is the worst-fit action)
    own_velocity: bool = False
    # how training slices are drawn (our addition): episode: an episode (or run) uniformly, then a
    # start in it (TorchRL's SliceSampler); step: every possible start alike, so longer episodes
    # weigh more; file: each dataset file alike, then every start in it alike
    sampling: Sampling = Sampling.episode

    @classmethod
    def associated_class(cls) -> type[MAIGDT]:
        return MAIGDT

    def __post_init__(self) -> None:
        for name in (
            "context",
            "embed",
            "n_layers",
            "n_heads",
            "phi_embed",
            "phi_layers",
            "z_dim",
            "lr",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("phi_offset", "warmup_steps", "grad_clip", "weight_decay"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        self.obs_norm = ObsNorm.coerce(self.obs_norm, "obs_norm")
        self.sampling = Sampling.coerce(self.sampling, "sampling")
        self.lr_schedule = LRSchedule.coerce(self.lr_schedule, "lr_schedule")
        for name in ("dropout", "phi_dropout", "ema_decay"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")
        if not 0 <= self.action_dropout <= 1:
            raise ValueError(f"action_dropout must be in [0, 1], got {self.action_dropout}")
        if not 0 <= self.lr_min_ratio <= 1:
            raise ValueError(f"lr_min_ratio must be in [0, 1], got {self.lr_min_ratio}")
        if self.own_velocity and self.mirror_augment:
            raise ValueError(
                "mirror_augment mirrors eq. 10's observation only; it cannot be "
                "combined with own_velocity"
            )
        if self.embed % self.n_heads or self.phi_embed % self.n_heads:
            raise ValueError(
                f"embed ({self.embed}) and phi_embed ({self.phi_embed}) must be multiples of "
                f"n_heads ({self.n_heads})"
            )

    @property
    def slice_len(self) -> int:
        """Steps per training slice: ``K`` context steps plus
        ``K - 1 + phi_offset`` look-ahead for Φ."""
        return 2 * self.context - 1 + self.phi_offset

    def input_dim(self, obs_dim: int) -> int:
        """The per-AUV state size the networks read: the env's observation (+ [u, v, r]
        with ``own_velocity``)."""
        return int(obs_dim) + (OWN_VELOCITY_DIM if self.own_velocity else 0)

    def arch(self, n_agents: int, obs_dim: int) -> dict:
        return {
            **{k: getattr(self, k) for k in ARCH_KEYS},
            "n_agents": int(n_agents),
            "obs_dim": int(obs_dim),
        }


# --------------------------------------------------------------------------- networks
def causal_mask(n: int, device=None) -> torch.Tensor:
    """``[n, n]`` float mask, ``-inf`` above the diagonal: token i attends to tokens <= i."""
    return nn.Transformer.generate_square_subsequent_mask(n, device=device)


def banded_causal_mask(n: int, width: int, device=None) -> torch.Tensor:
    """``[n, n]`` float mask: token i attends to tokens ``i - width + 1 .. i`` only."""
    i = torch.arange(n, device=device)
    lag = i[:, None] - i[None, :]
    return torch.zeros(n, n, device=device).masked_fill((lag < 0) | (lag >= width), float("-inf"))


def _encoder(width: int, layers: int, heads: int, dropout: float, device) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        width,
        heads,
        4 * width,
        dropout,
        activation="gelu",
        batch_first=True,
        norm_first=True,
        device=device,
    )
    return nn.TransformerEncoder(
        layer, layers, norm=nn.LayerNorm(width, device=device), enable_nested_tensor=False
    )


class _PhiNet(nn.Module):
    """Φ for one AUV: a slice ``[..., 2K-1, obs]`` in time order -> ``z`` of its first ``K``
    steps ``[..., K, z_dim]``."""

    def __init__(self, *, obs_dim, context, width, layers, heads, z_dim, dropout, device=None):
        super().__init__()
        self.context = context
        self.embed = nn.Linear(obs_dim, width, device=device)
        self.pos = nn.Embedding(2 * context - 1, width, device=device)  # position in reversed order
        self.drop = nn.Dropout(dropout)
        self.encoder = _encoder(width, layers, heads, dropout, device)
        self.head = nn.Linear(width, z_dim, device=device)

    def tokens(self, seq: torch.Tensor) -> torch.Tensor:
        """Per-token outputs ``[..., L, z_dim]`` in time order: the slice runs reversed through the
        encoder with a banded causal mask, so the token of state ``t`` sees
        ``t .. t+K-1`` per layer."""
        lead, n = seq.shape[:-2], seq.shape[-2]
        x = seq.flip(-2).reshape(-1, n, seq.shape[-1])
        h = self.drop(self.embed(x) + self.pos.weight[:n])
        h = self.encoder(h, mask=banded_causal_mask(n, self.context, x.device))
        return self.head(h).flip(-2).reshape(*lead, n, -1)

    def forward(self, seq: torch.Tensor) -> torch.Tensor:
        return self.tokens(seq)[..., : self.context, :]


class _GDTNet(nn.Module):
    """The decision transformer for one AUV: ``[..., K, z + obs + act]`` (z, scaled s, normalised a
    per step) -> the action predicted at every step's state token, in ``[-1, 1]`` ``[..., K, act]``.

    (No buffers in the per-AUV nets: TorchRL keeps a meta-device template of them.)"""

    def __init__(
        self,
        *,
        obs_dim,
        context,
        width,
        layers,
        heads,
        z_dim,
        dropout,
        act_dim,
        action_dropout=0.0,
        device=None,
    ):
        super().__init__()
        self.sizes = (z_dim, obs_dim, act_dim)
        self.action_dropout = float(action_dropout)
        self.embed_z = nn.Linear(z_dim, width, device=device)
        self.embed_s = nn.Linear(obs_dim, width, device=device)
        self.embed_a = nn.Linear(self.sizes[2], width, device=device)
        self.pos = nn.Embedding(context, width, device=device)
        self.ln = nn.LayerNorm(width, device=device)
        self.drop = nn.Dropout(dropout)
        self.encoder = _encoder(width, layers, heads, dropout, device)
        self.head = nn.Linear(width, self.sizes[2], device=device)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead, k = x.shape[:-2], x.shape[-2]
        z, s, a = x.reshape(-1, k, x.shape[-1]).split(self.sizes, dim=-1)
        pos = self.pos.weight[:k]
        ea = self.embed_a(a)
        p = self.action_dropout
        if p >= 1.0:
            ea = torch.zeros_like(ea)
        elif p > 0 and self.training:
            # one Bernoulli per (sequence, step): the token is there or blank
            ea = ea * (torch.rand(ea.shape[:-1] + (1,), device=ea.device) >= p).to(ea.dtype)
        # [B,K,3,W]
        tok = torch.stack((self.embed_z(z) + pos, self.embed_s(s) + pos, ea + pos), dim=2)
        h = self.drop(self.ln(tok.reshape(tok.shape[0], 3 * k, -1)))
        h = self.encoder(h, mask=causal_mask(3 * k, x.device), is_causal=True)
        return torch.tanh(self.head(h[:, 1::3])).reshape(*lead, k, -1)  # at the state tokens


class _MultiAgent(MultiAgentNetBase):
    """A per-AUV network on inputs ``[..., N, K, features]`` (agent dim -3), weights shared or
    stacked per AUV (TorchRL's vmap over parameter stacks)."""

    def __init__(self, net_cls, n_agents: int, share_params: bool, device=None, **kwargs):
        self._net_cls = net_cls
        super().__init__(
            n_agents=n_agents,
            centralized=False,
            share_params=share_params,
            agent_dim=-3,
            device=device,
            **kwargs,
        )

    def _build_single_net(self, *, device, **kwargs):
        return self._net_cls(device=device, **kwargs)

    def _pre_forward_check(self, inputs):
        if inputs.shape[-3] != self.n_agents:
            raise ValueError(
                f"expected {self.n_agents} AUVs in dim -3 of the input, got shape "
                f"{list(inputs.shape)}"
            )
        return inputs


class MAIGDTModel(nn.Module):
    """Φ and the decision transformer of every AUV.

    ``forward(obs [B, L, N, obs], action [B, K, N, 2]) -> predicted actions [B, K, N, 2]`` with
    ``L = cfg.slice_len = 2K - 1 + phi_offset`` (training layout: the first ``K`` steps are the
    context, the ``2K - 1`` from ``phi_offset`` on feed Φ).
    """

    def __init__(
        self,
        cfg: MAIGDTConfig,
        obs_dim: int,
        n_agents: int,
        low,
        high,
        device="cpu",
        obs_stats: tuple[torch.Tensor, torch.Tensor] | None = None,
    ):
        super().__init__()
        # obs_dim: the env's observation; self.obs_dim: the state the networks read (cfg.input_dim)
        self.cfg, self.env_obs_dim, self.n_agents = cfg, int(obs_dim), int(n_agents)
        self.obs_dim = obs_dim = cfg.input_dim(obs_dim)
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.act_dim = int(low.numel())
        common = {
            "obs_dim": obs_dim,
            "context": cfg.context,
            "heads": cfg.n_heads,
            "z_dim": cfg.z_dim,
        }
        if cfg.obs_norm == "dataset" and obs_stats is not None:
            mean, std = (torch.as_tensor(t, dtype=torch.float32, device=device) for t in obs_stats)
            self.obs = Affine(1.0 / std, -mean / std)
        else:
            # obs_norm=dataset without stats: placeholders that a checkpoint's state dict overwrites
            scale = cfg.obs_scale if cfg.obs_norm == "scale" else 1.0
            self.obs = Affine(torch.full((obs_dim,), float(scale), device=device))
        self.act = action_normaliser(low.to(device), high.to(device))  # [low, high] -> [-1, 1]
        self.register_buffer("low", low.to(device).clone())
        self.register_buffer("high", high.to(device).clone())
        self.phi = _MultiAgent(
            _PhiNet,
            n_agents,
            cfg.share_params,
            device=device,
            width=cfg.phi_embed,
            layers=cfg.phi_layers,
            dropout=cfg.phi_dropout,
            **common,
        )
        self.dt = _MultiAgent(
            _GDTNet,
            n_agents,
            cfg.share_params,
            device=device,
            width=cfg.embed,
            layers=cfg.n_layers,
            act_dim=self.act_dim,
            dropout=cfg.dropout,
            action_dropout=cfg.action_dropout,
            **common,
        )

    @property
    def context(self) -> int:
        return self.cfg.context

    def z(self, seq: torch.Tensor) -> torch.Tensor:
        """A slice ``[..., N, 2K-1, obs]`` (time order) -> ``z`` of its ``K`` context steps
        ``[..., N, K, z_dim]``."""
        k = self.context
        if seq.shape[-2] != 2 * k - 1:
            raise ValueError(
                f"Φ reads slices of {2 * k - 1} steps (2K-1, K={k}) in dim -2, got "
                f"shape {list(seq.shape)}"
            )
        return self.phi(self.obs(seq))

    def predict(self, z: torch.Tensor, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``z [..., N, K, z]``, ``obs [..., N, K, obs]``, ``action [..., N, K, 2]``
        -> ``[..., N, K, 2]``."""
        u = self.dt(torch.cat((z, self.obs(obs), self.act(action)), dim=-1))
        return self.low + (u + 1.0) * 0.5 * (self.high - self.low)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        k, off, n = self.context, self.cfg.phi_offset, self.cfg.slice_len
        if obs.shape[-3] != n:
            raise ValueError(
                f"expected {n} steps (2K-1+phi_offset, K={k}) in dim -3, got "
                f"shape {list(obs.shape)}"
            )
        z = self.z(obs[..., off:, :, :].transpose(-2, -3))  # [B, N, K, z]
        return self.predict(
            z, obs[..., :k, :, :].transpose(-2, -3), action.transpose(-2, -3)
        ).transpose(-2, -3)


def observation_stats(
    obs: torch.Tensor, min_std: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-feature mean and std of observations ``[..., obs]`` pooled over every step and AUV
    (``obs_norm=dataset``); a feature that barely varies keeps std ``max(std, min_std)``."""
    flat = obs.reshape(-1, obs.shape[-1]).double()
    return flat.mean(0).float(), flat.std(0).clamp_min(min_std).float()


def sequence_batch(flat: TensorDictBase, slice_len: int, context: int) -> TensorDictBase:
    """A flat ``load_sequences`` sample ``[n * slice_len]`` -> ``TensorDict [n]`` with
    ``("agents", "observation")`` ``[n, slice_len, N, obs]`` and
    ``("agents", "action")`` ``[n, K, N, 2]``."""
    seq = flat.reshape(-1, slice_len)
    obs = seq.get(OBS_KEY)
    act = seq.get(ACTION_KEY)[:, :context]
    n = obs.shape[0]
    return TensorDict({"agents": TensorDict({"observation": obs, "action": act}, [n])}, [n])


# --------------------------------------------------------------------------- training
def lr_factor(cfg: MAIGDTConfig, updates: int):
    """Learning-rate factor of update ``i`` of ``updates``: linear warm-up, then
    constant or cosine decay."""
    warm = max(1, cfg.warmup_steps)

    def factor(i: int) -> float:
        if i < warm:
            return (i + 1) / warm
        if cfg.lr_schedule == "constant":
            return 1.0
        progress = min(1.0, (i - warm) / max(1, updates - 1 - warm))
        return cfg.lr_min_ratio + (1.0 - cfg.lr_min_ratio) * 0.5 * (
            1.0 + math.cos(math.pi * progress)
        )

    return factor


def _ema_update(decay: float):
    """``AveragedModel`` update with the EMA decay ramped up as ``min(decay, (1 + n) / (10 + n))``,
    so that the first updates' weights do not linger in a short run."""

    def update(averaged: list[torch.Tensor], current: list[torch.Tensor], n_averaged) -> None:
        n = float(n_averaged)
        torch._foreach_lerp_(averaged, current, 1.0 - min(decay, (1.0 + n) / (10.0 + n)))

    return update


class MAIGDT(Learner):
    """Model, ``DTLoss``, AdamW with linear warm-up, and one update step.

    ``conditions``: ``{task: the expert trajectory its policy is conditioned on}``;
    ``obs_stats``: the training observations' (mean, std) with ``obs_norm=dataset``;
    ``dataset_scores``: ``{task: the dataset's own returns}``, shown beside each evaluation."""

    ALGO = "maigdt"
    SOURCE = "offline"
    NESTED_EVALUATIONS = True
    PROGRESS_KEYS = (("loss", "loss"),)

    def __init__(
        self,
        cfg: MAIGDTConfig,
        specs: AgentSpecs,
        experiment=None,
        *,
        obs_stats=None,
        conditions: Mapping | None = None,
        dataset_scores: Mapping | None = None,
    ):
        super().__init__()
        self.cfg, self.specs = cfg, specs
        updates = int(getattr(experiment, "updates", 0) or 0)
        if cfg.obs_norm == "dataset" and obs_stats is None:
            raise ValueError(
                "obs_norm=dataset needs the training observations' (mean, std): pass obs_stats"
            )
        low, high, device = specs.action_low.cpu(), specs.action_high.cpu(), specs.device
        # the normalisation is fixed before the EMA copy is made
        # (AveragedModel also averages buffers)
        self.model = MAIGDTModel(
            cfg, specs.obs_dim, specs.n_agents, low, high, device=device, obs_stats=obs_stats
        )
        self.module = TensorDictModule(
            self.model, in_keys=[OBS_KEY, ACTION_KEY], out_keys=[ACTION_PRED_KEY]
        )
        self.loss = DTLoss(self.module, loss_function="l2")
        self.loss.set_keys(action_target=ACTION_KEY, action_pred=ACTION_PRED_KEY)
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.AdamW(self.params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, lr_factor(cfg, updates))
        self.ema = None
        if cfg.ema_decay > 0:  # torch's weight averaging with a warm-up-aware EMA
            self.ema = AveragedModel(
                self.model, multi_avg_fn=_ema_update(cfg.ema_decay), use_buffers=True
            )
        self.conditions: dict[str, torch.Tensor] = dict(conditions or {})
        self.dataset_scores: dict = {k: dict(v) for k, v in (dataset_scores or {}).items()}

    def offline_batch(self, sample: TensorDictBase) -> TensorDictBase:
        """A flat dataset sample of whole slices as the sequences an update reads."""
        return sequence_batch(sample, self.cfg.slice_len, self.cfg.context)

    def metrics(self) -> dict:
        """What ``metrics.json`` adds: the datasets' own scores."""
        return {"dataset": self.dataset_scores}

    def check_resume(self, path, extra: Mapping) -> None:
        check_arch(
            path, extra.get("arch") or {}, self.cfg.arch(self.specs.n_agents, self.specs.obs_dim)
        )

    def policy_modules(self) -> dict:
        return {"model": self.policy_model}

    def validation_policies(self, tasks) -> dict:
        return {t: MAIGDTPolicy(self.policy_model, self.conditions[t], name=t) for t in tasks}

    def after_validation(self, row: dict) -> None:
        for task, score in self.dataset_scores.items():
            if task in row:
                row[task].update({f"dataset_{k}": v for k, v in score.items()})
        self.model.train()

    @property
    def policy_model(self) -> MAIGDTModel:
        """The weights the policy runs: the EMA copy when ``ema_decay > 0``,
        else the trained ones."""
        return self.ema.module if self.ema is not None else self.model

    def checkpoint_modules(self) -> dict:
        mods = {"model": self.model, "optimizer": self.optimizer, "scheduler": self.scheduler}
        return {**mods, "ema": self.ema} if self.ema is not None else mods

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One AdamW step on a :func:`sequence_batch` ``batch``; returns ``loss``,
        ``grad_norm``, ``lr``."""
        step = self.n_updates
        self.n_updates += 1
        self.model.train()
        loss = self.loss(batch)["loss"]
        check_finite({"loss_action": loss}, step)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.cfg.grad_clip if self.cfg.grad_clip > 0 else math.inf
        gnorm = nn.utils.clip_grad_norm_(self.params, clip)
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        lr = self.optimizer.param_groups[0]["lr"]
        self.scheduler.step()
        # no host round-trip until logged
        return {"loss": loss.detach(), "grad_norm": gnorm.detach(), "lr": float(lr)}


# --------------------------------------------------------------------------- checkpoints
def check_arch(path, saved: Mapping, wanted: Mapping) -> None:
    """One-line ValueError when a checkpoint's network sizes differ from ``wanted``."""

    # a setting added later is absent from older checkpoints: they were made at its default
    def value(k):
        return saved.get(k, getattr(MAIGDTConfig, k, None))

    diff = [f"{k}={value(k)!r} (wanted {wanted[k]!r})" for k in wanted if value(k) != wanted[k]]
    if diff:
        raise ValueError(f"{path}: checkpoint of another MAIGDT architecture: {', '.join(diff)}")


def model_from_state(
    state: Mapping, low, high, path="<checkpoint>", wanted_arch: Mapping | None = None, device="cpu"
) -> MAIGDTModel:
    """The :class:`MAIGDTModel` a checkpoint holds (sizes from its ``extra["arch"]``)."""
    extra = state["extra"]
    arch = extra.get("arch")
    if not arch:
        raise ValueError(f"{path}: MAIGDT checkpoint without its architecture ('arch') entry")
    if wanted_arch is not None:
        check_arch(path, arch, wanted_arch)
    cfg = MAIGDTConfig.from_record(
        {**extra.get("config", {}), **{k: arch[k] for k in ARCH_KEYS if k in arch}}
    )
    model = MAIGDTModel(cfg, arch["obs_dim"], arch["n_agents"], low, high, device=device)
    weights = state["modules"]["model"]
    if "ema" in state["modules"]:  # the averaged weights, as the policy ran them during training
        weights = {
            k.removeprefix("module."): v
            for k, v in state["modules"]["ema"].items()
            if k != "n_averaged"
        }
    try:
        model.load_state_dict({k: v.to(device) for k, v in weights.items()})
    except (RuntimeError, KeyError) as exc:
        raise ValueError(
            f"{path}: MAIGDT weights do not fit the architecture {arch} "
            f"({str(exc).splitlines()[0]})"
        ) from None
    return model


@register_policy_loader("maigdt")
def policy_from_checkpoint(state: dict, env, path="<checkpoint>") -> MAIGDTPolicy:
    """A :class:`MAIGDTPolicy` for ``env``, conditioned on the expert trajectory the checkpoint
    stored for ``env``'s scenario (``extra["condition"][scenario]``)."""
    extra = state["extra"]
    check_provenance(
        path, {k: v for k, v in extra.items() if k != "scenario"}, algo="maigdt", env=env
    )
    cond = extra.get("condition") or {}
    name = env.scenario.name
    if name not in cond:
        raise ValueError(
            f"{path}: checkpoint holds no conditioning trajectory for scenario {name!r} "
            f"(it has {sorted(cond)})"
        )
    # built on the env's device (TorchRL's multi-agent nets keep a meta-device template: no .to())
    specs = AgentSpecs.of_env(env)
    model = model_from_state(
        state, specs.action_low.cpu(), specs.action_high.cpu(), path, device=env.device
    ).eval()
    return MAIGDTPolicy(model, torch.as_tensor(cond[name]).to(env.device), name=f"{path} [{name}]")
