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
* :func:`make_replay_buffer`, :func:`save_checkpoint` / :func:`load_checkpoint` (networks,
  optimisers, buffer, counters and every RNG state, written atomically); :func:`make_logger`
  (a TorchRL CSV, TensorBoard, wandb or MLflow logger),
  :func:`rewind_logger` (a resumed run's log cut back to its checkpoint) and :func:`validate_and_log` (one validation evaluation into the run's history).
"""

from __future__ import annotations

import importlib.util
import os
import random
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import (
    Bounded,
    Composite,
    LazyTensorStorage,
    RandomSampler,
    TensorDictReplayBuffer,
)
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, SoftUpdate

from ..choices import LoggerBackend
from ..utils.torch_files import load_state, save_state

__all__ = [
    "OBS_KEY", "OWN_VELOCITY_KEY", "PERTURBED_KEY", "ACTION_KEY", "ABSORBING_KEY", "REWARD_KEY", "DONE_KEY", "TERMINATED_KEY", "VALUE_KEY",
    "Affine", "make_actor", "actor_nll", "make_critic", "make_sac_loss", "expand_done_to_agents",
    "episode_start_mask", "make_replay_buffer", "save_checkpoint", "load_checkpoint", "rng_state", "set_rng_state",
    "make_logger", "NonFiniteLossError", "check_finite", "validate_and_log", "config_from",
]

OBS_KEY = ("agents", "observation")
OWN_VELOCITY_KEY = ("agents", "velocity")  # body velocity [u, v, r] beside the observation (not part of eq. 10)
PERTURBED_KEY = "perturbed"  # [.., 1] bool in burst-noise datasets: the step's action was perturbed
ACTION_KEY = ("agents", "action")
ABSORBING_KEY = ("agents", "absorbing")  # [B, N, 1] float: 1 in DAC's absorbing state
REWARD_KEY = ("agents", "reward")
DONE_KEY = ("agents", "done")
TERMINATED_KEY = ("agents", "terminated")
VALUE_KEY = ("agents", "state_action_value")


# --------------------------------------------------------------------------- configs
def config_from(cls, cfg):
    """``cfg`` (a ``cls``, a plain mapping or an OmegaConf node, structured or not) as a ``cls``."""
    if isinstance(cfg, cls):
        return cfg
    if isinstance(cfg, Mapping) and not hasattr(cfg, "_metadata"):
        return cls(**cfg)
    from omegaconf import OmegaConf

    obj = OmegaConf.to_object(cfg)
    return obj if isinstance(obj, cls) else cls(**obj)


# --------------------------------------------------------------------------- networks
class Affine(nn.Module):
    """``x * scale + shift`` with fixed (saved) buffers: the inputs' fixed normalisation."""

    def __init__(self, scale, shift=0.0):
        super().__init__()
        scale = torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.clone())
        self.register_buffer("shift", torch.as_tensor(shift, dtype=torch.float32).expand_as(scale).clone())

    def forward(self, x):
        return x * self.scale + self.shift


def action_normaliser(low: torch.Tensor, high: torch.Tensor) -> Affine:
    """Maps the action box ``[low, high]`` onto ``[-1, 1]``."""
    half = (high - low) / 2.0
    return Affine(1.0 / half, -(low + half) / half)


def make_actor(obs_dim: int, n_agents: int, low: torch.Tensor, high: torch.Tensor, *, hidden: int = 256,
               depth: int = 2, share_params: bool = True, obs_scale: float = 1.0,
               return_log_prob: bool = False, device="cpu") -> ProbabilisticActor:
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
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * act_dim, n_agents=n_agents, centralized=False,
                      share_params=share_params, depth=depth, num_cells=hidden, activation_class=nn.ReLU,
                      device=device),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    ).to(device)
    module = TensorDictModule(net, in_keys=[OBS_KEY], out_keys=[("agents", "loc"), ("agents", "scale")])
    spec = Bounded(low=low.expand(n_agents, act_dim), high=high.expand(n_agents, act_dim),
                   shape=(n_agents, act_dim), device=device)
    return ProbabilisticActor(
        module, in_keys=[("agents", "loc"), ("agents", "scale")], out_keys=[ACTION_KEY], spec=spec,
        distribution_class=TanhNormal, distribution_kwargs={"low": low, "high": high},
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

    def __init__(self, obs_dim, act_dim, n_agents, hidden, depth, share_params, obs_scale, low, high, device):
        super().__init__()
        self.obs = Affine(torch.full((obs_dim,), float(obs_scale)))
        self.act = action_normaliser(low, high)
        self.mlp = MultiAgentMLP(n_agent_inputs=obs_dim + 1 + act_dim, n_agent_outputs=1, n_agents=n_agents,
                                 centralized=True, share_params=share_params, depth=depth, num_cells=hidden,
                                 activation_class=nn.ReLU, device=device)

    def forward(self, obs, absorbing, action):
        return self.mlp(torch.cat((self.obs(obs), absorbing, self.act(action)), dim=-1))


def make_critic(obs_dim: int, n_agents: int, low: torch.Tensor, high: torch.Tensor, *, hidden: int = 256,
                depth: int = 2, share_params: bool = False, obs_scale: float = 1.0,
                device="cpu") -> TensorDictModule:
    """Centralised Q critic (CTDE). Reads ``("agents", "observation" | "absorbing" | "action")``,
    writes ``("agents", "state_action_value")`` ``[B, N, 1]``.

    ``share_params=False`` gives each AUV its own centralised head (MADDPG-style, needed when
    AUVs get different rewards); ``True`` is one joint Q copied to every AUV.
    """
    low = torch.as_tensor(low, dtype=torch.float32, device=device)
    high = torch.as_tensor(high, dtype=torch.float32, device=device)
    net = _JointQ(obs_dim, low.numel(), n_agents, hidden, depth, share_params, obs_scale, low, high,
                  device).to(device)
    return TensorDictModule(net, in_keys=[OBS_KEY, ABSORBING_KEY, ACTION_KEY], out_keys=[VALUE_KEY])


def make_sac_loss(actor: ProbabilisticActor, critic: TensorDictModule, cfg) -> tuple[SACLoss, SoftUpdate]:
    """TorchRL ``SACLoss`` (2 Q nets, TD(0) with ``cfg.gamma``, learned alpha) on the nested keys,
    and the ``SoftUpdate`` (``cfg.tau``) of its target critics.

    The batch must hold ``("next", "agents", "reward" | "done" | "terminated")`` ``[B, N, 1]``
    (:func:`expand_done_to_agents` makes the flags). The target entropy is ``-2`` per AUV.
    """
    target_entropy = getattr(cfg, "target_entropy", "auto")
    if target_entropy == "auto":  # -dim(a_i): SACLoss's own "auto" would count all AUVs' actions
        spec = actor.spec
        spec = spec[ACTION_KEY] if isinstance(spec, Composite) else spec
        target_entropy = -float(spec.shape[-1])
    loss = SACLoss(actor, critic, num_qvalue_nets=2, loss_function="l2",
                   alpha_init=getattr(cfg, "alpha_init", 1.0), target_entropy=target_entropy)
    loss.set_keys(action=ACTION_KEY, state_action_value=VALUE_KEY, reward=REWARD_KEY, done=DONE_KEY,
                  terminated=TERMINATED_KEY)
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


# --------------------------------------------------------------------------- replay buffer
def make_replay_buffer(size: int, batch_size: int, device="cpu") -> TensorDictReplayBuffer:
    """Uniform replay over a ``LazyTensorStorage`` of ``size`` transitions."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(int(size), device=torch.device(device)),
                                  sampler=RandomSampler(), batch_size=int(batch_size))


# --------------------------------------------------------------------------- checkpoints
def rng_state(env=None) -> dict:
    """The global torch / numpy / random states, plus ``env.rng`` when given."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if env is not None and hasattr(env, "rng_states"):
        state.update(env.rng_states())
    elif env is not None and getattr(env, "rng", None) is not None:
        state["env"] = env.rng.get_state()
    return state


def set_rng_state(state: Mapping, env=None) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if env is not None and hasattr(env, "set_rng_states"):
        env.set_rng_states(state)
    elif env is not None and "env" in state:
        env.rng.set_state(state["env"])


def _buffer_state(buffer: TensorDictReplayBuffer) -> dict:
    """The buffer's state with only its filled rows (a ``LazyTensorStorage`` state_dict would
    hold the whole preallocated capacity)."""
    sd = buffer.state_dict()
    n = len(buffer)
    data = buffer.storage[:n].clone() if n else None
    sd["_storage"] = {"_storage": {}, "initialized": False, "_len": 0}
    return {"state": sd, "data": data}


def _load_buffer_state(buffer: TensorDictReplayBuffer, state: dict) -> None:
    if len(buffer):
        raise ValueError("load_checkpoint restores into an empty replay buffer only")
    sd = dict(state["state"])
    if state["data"] is not None:
        buffer.extend(state["data"])  # into rows 0..n-1, in storage order, as they were
    sd["_storage"] = buffer.storage.state_dict()  # what is now there (no copy: same tensors)
    buffer.load_state_dict(sd)  # writer cursor, sampler, batch size as they were


def save_checkpoint(path, modules: Mapping[str, Any], buffer: TensorDictReplayBuffer | None = None,
                    counters: Mapping[str, Any] | None = None, env=None, extra: Mapping | None = None) -> Path:
    """Write ``{name: obj.state_dict()}`` for every module / optimiser in ``modules``, the
    replay buffer, ``counters`` and the RNG states to ``path`` (temp file + ``os.replace``), as
    tensors and plain data only (:mod:`fisher_rl.utils.torch_files`)."""
    state = {
        "modules": {k: v.state_dict() for k, v in modules.items()},
        "buffer": None if buffer is None else _buffer_state(buffer),
        "counters": dict(counters or {}),
        "rng": rng_state(env),
        "extra": dict(extra or {}),
    }
    return save_state(path, state)


def load_checkpoint(path, modules: Mapping[str, Any], buffer: TensorDictReplayBuffer | None = None, env=None,
                    restore_rng: bool = True) -> dict:
    """Restore what :func:`save_checkpoint` wrote into ``modules`` (same names) and ``buffer``;
    returns ``{"counters": ..., "extra": ...}``."""
    state = load_state(path, what="checkpoint")
    missing = set(modules) - set(state["modules"])
    if missing:
        raise KeyError(f"{path}: checkpoint has no state for {sorted(missing)}")
    for k, obj in modules.items():
        obj.load_state_dict(state["modules"][k])
    if buffer is not None and state["buffer"] is not None:
        _load_buffer_state(buffer, state["buffer"])
    if restore_rng:
        set_rng_state(state["rng"], env)
    return {"counters": state["counters"], "extra": state["extra"]}


# --------------------------------------------------------------------------- NaN guard
class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; training stops and the last good checkpoint is kept."""


def check_finite(losses: Mapping[str, torch.Tensor], step: int) -> None:
    """Raise :class:`NonFiniteLossError` naming the update ``step`` and the first loss in
    ``losses`` (``{name: scalar tensor}``) that is not finite.  Call before ``backward()`` so
    no optimiser ever steps on a NaN. The check is one host round-trip per call, whatever the
    number of losses (one per optimiser phase of an update: MADAC has two, D and SAC)."""
    values = [value.detach() if torch.is_tensor(value) else torch.as_tensor(value) for value in losses.values()]
    if not values or bool(torch.stack([torch.isfinite(v).all() for v in values]).all()):
        return
    for name, v in zip(losses, values, strict=True):
        if not bool(torch.isfinite(v).all()):
            raise NonFiniteLossError(f"update {step}: {name} is {float(v.float().mean())} (not finite); "
                                     "stopped, the last checkpoint is kept")


# --------------------------------------------------------------------------- logging
#: the optional package each logger needs beyond the base install, and its extra
_LOGGER_PACKAGES = {"wandb": "wandb", "mlflow": "mlflow"}


def make_logger(run_dir, exp_name: str, backend: str = "csv"):
    """A TorchRL logger (``torchrl.record.loggers.get_logger``) writing under ``run_dir``; ``none``
    gives ``None``:

    * ``csv``: ``<run_dir>/<exp_name>/scalars/*.csv``; ``tensorboard``: ``<run_dir>/<exp_name>/``;
    * ``wandb``: an offline run in ``<run_dir>/wandb/offline-run-*`` (project ``fisher_rl``, run
      name ``exp_name``; ``wandb sync`` uploads it), a new run per call;
    * ``mlflow``: the file store ``<run_dir>/mlruns`` (experiment ``exp_name``); a run of an
      earlier stage still active in this process is ended first.

    wandb and mlflow are the optional extras ``fisher_rl[wandb]`` and ``fisher_rl[mlflow]``."""
    backend = LoggerBackend.coerce(backend, "logger")
    if backend == LoggerBackend.none:
        return None
    package = _LOGGER_PACKAGES.get(str(backend))
    if package is not None and importlib.util.find_spec(package) is None:
        raise ValueError(f"logger={backend} needs the {package} package: "
                         f"pip install 'fisher_rl[{package}]'")
    from torchrl.record.loggers import get_logger

    run_dir = Path(run_dir)
    if backend == LoggerBackend.wandb:
        offline = {"mode": "offline", "project": "fisher_rl", "reinit": "create_new"}
        return get_logger("wandb", str(run_dir), exp_name, wandb_kwargs=offline)
    if backend == LoggerBackend.mlflow:
        import mlflow

        # TorchRL hands MLflow a file:// store, which MLflow 3 serves only when asked to
        os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        if mlflow.active_run() is not None:  # TorchRL's logger logs to the active run
            mlflow.end_run()
        return get_logger("mlflow", str(run_dir / "mlruns"), exp_name)
    return get_logger(str(backend), str(run_dir), exp_name)


def rewind_logger(logger, step: int) -> None:
    """Drop what ``logger`` holds past ``step``, the step of the checkpoint a run resumes from.

    A killed run logged past its last checkpoint; the resumed run logs those steps again. Without
    this, TorchRL's CSV files (opened for appending) would hold the replayed points twice and a
    curve read from them would double back. CSV rows with a larger step are removed (each file
    rewritten atomically); TensorBoard gets the purge event its ``SummaryWriter(purge_step=...)``
    writes, so its reader drops the older events from ``step + 1`` on. A resumed run's wandb and
    MLflow loggers are new runs, with nothing to cut."""
    if logger is None:
        return
    from torchrl.record.loggers.csv import CSVLogger
    from torchrl.record.loggers.tensorboard import TensorboardLogger

    if isinstance(logger, CSVLogger):
        from ..utils.io import atomic_write_text

        experiment = logger.experiment
        scalars = Path(experiment.log_dir, "scalars")
        for key in [k for k in experiment.files if Path(k).parent.resolve().is_relative_to(scalars.resolve())]:
            experiment.files.pop(key).close()  # an open append handle would go on writing to the replaced file
        for path in sorted(scalars.rglob("*.csv")):
            rows = path.read_text().splitlines(keepends=True)
            kept = [r for r in rows if r.strip() and int(float(r.split(",", 1)[0])) <= step]
            if len(kept) != len(rows):
                atomic_write_text(path, "".join(kept))
    elif isinstance(logger, TensorboardLogger):
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog

        writer = logger.experiment.file_writer
        writer.add_event(Event(step=step + 1, file_version="brain.Event:2"))
        writer.add_event(Event(step=step + 1, session_log=SessionLog(status=SessionLog.START)))
        writer.flush()


# --------------------------------------------------------------------------- loop helpers
def validate_and_log(validation, policies, counters: dict, history: dict, out_dir=None, save_policy=None, *,
                     nested: bool = False, logger=None, diagnostics: Mapping | None = None) -> dict:
    """One validation evaluation (:class:`~fisher_rl.eval.validation.Validation`) of ``policies``
    (``{task: policy}``), the running best updated (``save_policy(path, record)`` saves the policy
    when it improves), the row appended to ``history["evaluations"]`` and logged (``eval/...``).

    A row holds the counters, ``score``, ``best`` (whether it improved), the indicators (flat
    for one task, under each task's name with ``nested=True``) and the learner's ``diagnostics``."""
    results = validation.evaluate(policies)
    improved = validation.consider(results, counters, out_dir, save_policy) if save_policy is not None else False
    row: dict = {k: counters[k] for k in ("frames", "episodes", "updates") if k in counters}
    if nested or len(results) != 1:
        row.update(results)
    else:
        row.update(next(iter(results.values())))
    row["score"] = validation.score(results)
    row["best"] = bool(improved)
    row.update(diagnostics or {})
    history["evaluations"].append(row)
    step = counters.get("frames") or counters.get("updates", 0)
    flat = {k: v for k, v in row.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    for task, ev in results.items():
        if nested or len(results) != 1:
            flat.update({f"{task}/{k}": v for k, v in ev.items()})
    if logger is not None:
        for k, v in flat.items():
            logger.log_scalar(f"eval/{k}", float(v), step=step)
    return row
