"""CQL: conservative Q-learning (Kumar et al. 2020), the offline baseline of FISHER stage 2.

Trained on the same offline TED datasets as MAIGDT, but with the env reward (eq. 15) of every
AUV, recomputed from the recorded positions for the run's reward setting
(:func:`offline_transitions`), so ``reward=cooperative|mixed|split`` all work from one file.

* per-AUV tanh-Gaussian actors (``common.make_actor``, decentralised execution);
* a CTDE critic with one centralised head per AUV (``common.make_critic(share_params=False)``),
  two copies (TorchRL's twin Q) and their Polyak targets (``SoftUpdate``);
* TorchRL's :class:`~torchrl.objectives.CQLLoss` for the SAC part (TD(0) target with the
  target critics, the actor loss, the learned entropy temperature, the BC actor loss) on the
  nested ``("agents", ...)`` keys, with only its conservative penalty replaced
  (:class:`MultiAgentCQLLoss`, whose docstring says why).

:func:`train_cql` is the loop: ``updates`` gradient steps on uniform batches of a
``TensorDictReplayBuffer``, deterministic evaluations in each task's env every
``eval_interval`` updates, periodic checkpoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import unravel_key
from torch import nn
from torchrl.data import Composite
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules.distributions.utils import rsample_and_log_prob
from torchrl.objectives import CQLLoss, SoftUpdate

from ..choices import DistanceLoss
from ..envs.rewards import reward_of_positions
from .common import (
    ABSORBING_KEY,
    ACTION_KEY,
    DONE_KEY,
    OBS_KEY,
    REWARD_KEY,
    TERMINATED_KEY,
    VALUE_KEY,
    check_finite,
    expand_done_to_agents,
    make_actor,
    make_critic,
)
from .learner import AgentSpecs, AlgorithmConfig, Learner
from .registry import (
    register_policy_loader,
)

__all__ = ["CQLConfig", "MultiAgentCQLLoss", "CQL", "offline_transitions", "dataset_returns"]

_POS = ("next", "agents", "position")
_TARGET_POS = ("next", "target", "position")
_KEYS = (
    OBS_KEY,
    ACTION_KEY,
    ("next", *OBS_KEY),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


@dataclass
class CQLConfig(AlgorithmConfig):
    """Hyperparameters of CQL (defaults: aviralkumar2907/CQL, docs/references.md §6)."""

    hidden: int = 256  # actor and critic width
    depth: int = 3  # hidden layers (3 x 256)
    lr_actor: float = 1e-4
    lr_critic: float = 3e-4
    lr_alpha: float = 1e-4  # the entropy temperature (the reference uses the policy lr)
    gamma: float = 0.99
    tau: float = 5e-3  # SoftUpdate of the target critics
    num_random: int = 10  # sampled actions per state and per kind (random, pi(s), pi(s'))
    min_q_weight: float = 5.0  # weight of the conservative penalty
    temperature: float = 1.0  # of the logsumexp
    alpha_init: float = 1.0
    deterministic_backup: bool = True  # TD target without the entropy term (as in the reference)
    # first updates train the actor by behaviour cloning (reference: policy_eval_start)
    bc_updates: int = 0
    loss_function: DistanceLoss = DistanceLoss.l2  # the critic's TD regression: l1 | l2 | smooth_l1
    share_actor_params: bool = True  # one policy for all (identical) AUVs
    obs_scale: float = 0.05  # fixed input scaling of observations (m, m/s, dB -> ~[-1, 1])
    grad_clip: float = 10.0  # 0: none

    @classmethod
    def associated_class(cls) -> type[CQL]:
        return CQL

    def __post_init__(self) -> None:
        for name in (
            "hidden",
            "lr_actor",
            "lr_critic",
            "lr_alpha",
            "num_random",
            "temperature",
            "alpha_init",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("depth", "min_q_weight", "bc_updates", "grad_clip"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")
        self.loss_function = DistanceLoss.coerce(self.loss_function, "loss_function")


# --------------------------------------------------------------------------- data
def offline_transitions(td: TensorDictBase, reward_cfg, obstacles) -> TensorDictBase:
    """Recorded TED steps ``[T]`` -> CQL training rows.

    ``("next", "agents", "reward")`` ``[T, N, 1]`` is eq. 15 recomputed from the recorded next
    positions (``("next", "agents" | "target", "position")``) in ``reward_cfg.setting`` with the
    task's ``obstacles`` (the file may have been recorded in another setting); the critic's
    absorbing-flag input is 0 (no absorbing states offline: terminal rows stop the bootstrap);
    the root done flags are copied per AUV (what the loss reads).
    """
    td = td.reshape(-1)
    for key in (*_KEYS[:4], _POS, _TARGET_POS):
        if key not in td.keys(True):
            raise KeyError(
                f"offline dataset has no {key!r} entry (expected the TED layout "
                "of the expert files)"
            )
    reward = reward_of_positions(td.get(_POS), td.get(_TARGET_POS), obstacles, reward_cfg)
    out = td.select(*_KEYS, strict=False)
    obs = out.get(OBS_KEY)
    zero = obs.new_zeros(*obs.shape[:-1], 1)
    out.set(ABSORBING_KEY, zero)
    out.set(("next", *ABSORBING_KEY), zero.clone())
    out.set(("next", *REWARD_KEY), reward.unsqueeze(-1).to(obs.dtype))
    for name in ("terminated", "truncated"):
        if ("next", name) not in out.keys(True):
            out.set(("next", name), torch.zeros_like(out.get(("next", "done"))))
    return expand_done_to_agents(out, obs.shape[-2])


def dataset_returns(td: TensorDictBase, episodes: torch.Tensor | None = None) -> torch.Tensor:
    """``[E, N]`` return of every recorded episode and AUV from :func:`offline_transitions` rows
    (``episodes``: the ``[T]`` episode ids of those rows)."""
    r = td.get(("next", *REWARD_KEY)).squeeze(-1)
    if episodes is None:
        return r.sum(0, keepdim=True)
    _, inv = torch.unique(episodes.reshape(-1), return_inverse=True)
    return torch.zeros(int(inv.max()) + 1, r.shape[-1], dtype=r.dtype).index_add_(0, inv, r)


# --------------------------------------------------------------------------- loss
class MultiAgentCQLLoss(CQLLoss):
    """TorchRL's ``CQLLoss`` with its conservative penalty (:meth:`cql_loss`) made multi-agent.

    Everything else is TorchRL's: the twin critics and their targets, the TD(0) value
    estimator on ``("next", "agents", "reward" | "done" | "terminated")``, the actor, BC and
    entropy-temperature losses.  Those already work on the nested ``[B, N]`` keys (log-probs
    are per AUV, ``[B, N]``, values ``[B, N, 1]``).  ``CQLLoss.cql_loss`` does not, for three
    reasons, so it is the only method replaced here:

    1. its random actions are ``uniform(-1, 1)`` of shape ``[B * R, action.shape[-1]]``: no AUV
       dimension (for N = 2 it even broadcasts silently into the wrong layout), and the
       ``[-1, 1]`` box and its density ``0.5 ** dim`` ignore the actor's action bounds
       (surge is in ``[0, 2.4]``).  Here they are uniform in the actor spec's box,
       ``[B * R, N, A]``, with that box's density;
    2. its sampled-action batches are built by ``_get_policy_actions``, whose key filter
       compares leaf names with the nested in-keys (so ``("agents", "observation")`` is
       dropped and the actor fails), and they would hold only the actor's inputs, while
       ``common.make_critic`` also reads ``("agents", "absorbing")``.  Here the actor's and the
       critic's inputs are repeated from the batch (:meth:`_samples`);
    3. its logsumexp runs over the 3 kinds of sample of one draw (``[B * R, 3]``) and averages
       over draws, not over the ``3 R`` actions of a state as in the reference implementation
       (aviralkumar2907/CQL, ``cql.py``).  Here it is over the ``3 R`` actions of each state and
       each AUV's Q head, and, as there, Q is evaluated at the current state for the actions
       sampled from pi(.|s') too.

    Q_i is a function of the joint action, so the importance weights use joint densities: the
    box's ``-N * sum(log(high - low))`` and ``sum_i log pi_i``.  The penalty of each Q net and
    AUV is ``w * T * logsumexp(Q_i / T) - w * Q_i(s, a_data)``; the two nets' penalties are
    summed and averaged over the batch and AUVs (as TorchRL reduces them).  The per-row
    penalties land in ``cql_q1_loss`` / ``cql_q2_loss`` ``[B, N]``, so ``with_lagrange=True``
    keeps working.
    """

    def __init__(self, actor_network, qvalue_network, *, action_key=ACTION_KEY, **kwargs):
        super().__init__(actor_network, qvalue_network, **kwargs)
        spec = actor_network.spec
        if isinstance(spec, Composite):  # the actor's spec is keyed by its (nested) action key
            spec = spec[action_key]
        self.register_buffer("action_low", spec.space.low.detach().clone())  # [N, A]
        self.register_buffer("action_high", spec.space.high.detach().clone())

    def _samples(self, data: TensorDictBase, like: TensorDictBase, repeats: int, with_policy: bool):
        """``[B * R]`` rows (``b * R + j``): the actor's and critic's inputs of ``like`` repeated
        ``R`` times; with ``with_policy``, actions ``a ~ pi(.|data)`` and their joint log-probs
        ``[B * R]`` (no gradient into the actor: the penalty trains the critics only).

        (``CQLLoss._get_policy_actions`` cannot be reused: its filter compares leaf names with
        the nested in-keys and drops ``("agents", "observation")``.)"""
        rows = like.shape[0] * repeats
        keys = {unravel_key(k) for k in (*self.actor_network.in_keys, *self.qvalue_network.in_keys)}
        keys.discard(unravel_key(self.tensor_keys.action))
        out = TensorDict(
            {k: like.get(k).repeat_interleave(repeats, dim=0) for k in keys}, batch_size=[rows]
        )
        if not with_policy:
            return out, None
        src = TensorDict(
            {k: data.get(k).repeat_interleave(repeats, dim=0) for k in self.actor_network.in_keys},
            batch_size=[rows],
        )
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.data.to_module(
                self.actor_network, preserve_module_state=False
            ),
        ):
            dist = self.actor_network.get_dist(src)
            action, log_prob = rsample_and_log_prob(dist)
        out.set(self.tensor_keys.action, action.detach())
        return out, log_prob.detach().reshape(rows, -1).sum(-1)

    def cql_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        keys = self.tensor_keys
        pred_q1, pred_q2 = tensordict.get(keys.pred_q1, None), tensordict.get(keys.pred_q2, None)
        if pred_q1 is None or pred_q2 is None:
            raise KeyError(
                f"no {keys.pred_q1!r} / {keys.pred_q2!r} in the batch: call q_loss before cql_loss"
            )
        if tensordict.ndim != 1:
            raise ValueError(
                f"MultiAgentCQLLoss takes a flat batch [B], got {list(tensordict.shape)}"
            )
        b, r = tensordict.shape[0], self.num_random
        low, high = self.action_low, self.action_high
        n = low.shape[0]
        rand, _ = self._samples(tensordict, tensordict, r, with_policy=False)
        rand.set(keys.action, low + (high - low) * torch.rand(b * r, *low.shape, device=low.device))
        curr, curr_logp = self._samples(tensordict, tensordict, r, with_policy=True)
        # a ~ pi(.|s') evaluated at s, as in the reference
        at_s, next_logp = self._samples(tensordict.get("next"), tensordict, r, with_policy=True)
        q = self._vmap_qvalue_networkN0(
            torch.cat([rand, curr, at_s], 0), self.qvalue_network_params
        )
        q = q.get(keys.state_action_value).reshape(self.num_qvalue_nets, 3, b, r, n)
        log_box = -torch.log(high - low).sum()  # density of the joint box: sum over AUVs and dims
        log_mu = torch.stack(
            [log_box.expand(b, r), curr_logp.reshape(b, r), next_logp.reshape(b, r)]
        )  # [3, B, R]
        x = (q - log_mu.unsqueeze(-1)) / self.temperature  # [nets, 3, B, R, N]
        lse = torch.logsumexp(x, dim=(1, 3)) * self.temperature  # [nets, B, N]
        data_q = torch.stack([pred_q1, pred_q2]).squeeze(-1)  # [nets, B, N]
        pen = self.min_q_weight * (lse - data_q)
        tensordict.set(keys.cql_q1_loss, pen[0])
        tensordict.set(keys.cql_q2_loss, pen[1])
        loss = self._reduce_loss(pen.sum(0), tensordict=tensordict)
        return loss, {}


# --------------------------------------------------------------------------- agent
class CQL(Learner):
    """Networks, loss and optimisers of multi-agent CQL, and its update step.

    ``dataset_scores``: ``{task: the dataset's own returns}``, shown beside each evaluation."""

    ALGO = "cql"
    SOURCE = "offline"
    NESTED_EVALUATIONS = True  # one row per evaluation, each task's indicators under its name
    PROGRESS_KEYS = (("loss_qvalue", "q"), ("loss_cql", "cql"))

    def __init__(self, cfg: CQLConfig, specs: AgentSpecs, experiment=None, *, dataset_scores=None):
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
        # one centralised head per AUV: the AUVs' rewards differ in the mixed and split settings
        self.critic = make_critic(obs_dim, n_agents, low, high, share_params=False, **kw)
        self.loss = MultiAgentCQLLoss(
            self.actor,
            self.critic,
            loss_function=cfg.loss_function,
            alpha_init=cfg.alpha_init,
            target_entropy=-float(low.numel()),  # -dim(a_i) per AUV ("auto" would count all AUVs)
            num_random=cfg.num_random,
            min_q_weight=cfg.min_q_weight,
            temperature=cfg.temperature,
            deterministic_backup=cfg.deterministic_backup,
        )
        self.loss.set_keys(
            action=ACTION_KEY,
            state_action_value=VALUE_KEY,
            reward=REWARD_KEY,
            done=DONE_KEY,
            terminated=TERMINATED_KEY,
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
        self.dataset_scores: dict = {k: dict(v) for k, v in (dataset_scores or {}).items()}

    def metrics(self) -> dict:
        """What ``metrics.json`` adds: the datasets' own scores."""
        return {"dataset": self.dataset_scores}

    def after_validation(self, row: dict) -> None:
        for task, score in self.dataset_scores.items():
            if task in row:
                row[task].update({f"dataset_{k}": v for k, v in score.items()})

    def checkpoint_modules(self) -> dict:
        """What a checkpoint stores (``loss`` holds actor, critics, targets and log alpha)."""
        return {"actor": self.actor, "loss": self.loss, **self.optimizers}

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient step of actor, critics and alpha on ``batch`` (the first ``bc_updates``
        train the actor by behaviour cloning)."""
        step = self.n_updates
        self.n_updates += 1
        out = self.loss(batch)
        actor_key = "loss_actor_bc" if step < self.cfg.bc_updates else "loss_actor"
        losses = {
            "loss_qvalue": out["loss_qvalue"],
            "loss_cql": out["loss_cql"],
            actor_key: out[actor_key],
            "loss_alpha": out["loss_alpha"],
        }
        check_finite(losses, step)
        for opt in self.optimizers.values():
            opt.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critic_params, self.cfg.grad_clip)
            nn.utils.clip_grad_norm_(self.actor_params, self.cfg.grad_clip)
        for opt in self.optimizers.values():
            opt.step()
        self.target_updater.step()
        keys = (
            "loss_qvalue",
            "loss_cql",
            "loss_actor",
            "loss_actor_bc",
            "loss_alpha",
            "alpha",
            "entropy",
        )
        return {k: out[k].detach() for k in keys}  # tensors: no host round-trip until logged


# --------------------------------------------------------------------------- training loop
@register_policy_loader("cql")
def policy_from_checkpoint(state: dict, env):
    """The trained actor of a CQL checkpoint, for ``env``."""
    cfg = CQLConfig.from_record(state["extra"]["config"])
    specs = AgentSpecs.of_env(env)
    actor = make_actor(
        specs.obs_dim,
        specs.n_agents,
        specs.action_low,
        specs.action_high,
        hidden=cfg.hidden,
        depth=cfg.depth,
        share_params=cfg.share_actor_params,
        obs_scale=cfg.obs_scale,
        device=specs.device,
    )
    actor.load_state_dict(state["modules"]["actor"])
    return actor
