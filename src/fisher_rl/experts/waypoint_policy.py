"""The sim2sim expert's point-reaching policy: SAC in :class:`~fisher_rl.envs.waypoint.WaypointEnv`.

docs/references.md §4.1, step 2: one AUV, in the real simulator without obstacles, learns to follow a
moving goal point (reward ``-distance - velocity MSE``); each AUV of the multi-agent task then
runs it towards its APF point to produce the expert demonstrations.

Using the shipped policy (``src/fisher_rl/experts/weights/waypoint.pt``)::

    from fisher_rl.experts.waypoint_policy import load_waypoint_policy, waypoint_action

    actor = load_waypoint_policy()             # ProbabilisticActor, ``actor.meta`` = its record
    cmd = waypoint_action(actor, eta, nu, goal_pos, goal_vel)   # [..., 2] = [v, omega]

where ``eta`` ``[..., 3]`` is the AUV's world pose ``[x, y, psi]``, ``nu`` ``[..., 3]`` its body
velocity ``[u, v, r]``, ``goal_pos``/``goal_vel`` ``[..., 2]`` the goal's world position and
velocity, for any leading dims (e.g. ``[B, N]`` for every AUV of a ``TrackingEnv``).  The
actor itself reads ``"observation"`` (:func:`~fisher_rl.envs.waypoint.waypoint_observation`, in
physical units; the network scales it) and writes ``"action"``.

Tracking error (:func:`evaluate_tracking`): on held-out goal paths, the mean over the steps
after a 5 s transient of the AUV-goal distance, with the deterministic action (``tanh`` of the
Gaussian mean).

Training (:func:`train_waypoint_policy`) is plain TorchRL SAC (``SACLoss`` with two Q-nets,
``SoftUpdate``, a ``Collector`` over the batched env, a ``TensorDictReplayBuffer`` on a
``LazyTensorStorage``); the policy is fully learned (no pursuit law inside).  What brought the
error under 0.2 m within a CPU budget of about 15 minutes:

* mirror augmentation: every transition is also stored reflected about the AUV's x axis;
* fine inputs: ``tanh(2 p)`` of the goal's relative position next to the scaled observation;
* potential-based shaping ``k (d - gamma d')`` in the SAC targets (optimal policy unchanged);
* ``gamma = 0.97``;
* an EMA of the actor's weights, and the checkpoint with the lowest error on validation paths
  (:data:`VALIDATION_SEED`, never the held-out :data:`HELD_OUT_SEED`) is the one returned.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, List  # noqa: UP035 (OmegaConf needs typing.List)

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from ..config import EnvConfig
from ..envs.waypoint import OBS_DIM, WaypointConfig, WaypointEnv, waypoint_observation
from ..sim.dynamics import FossenParams
from ..utils.io import atomic_path
from ..utils.threads import restores_torch_threads
from ..utils.torch_files import to_plain

__all__ = [
    "WaypointTrainConfig", "make_waypoint_actor", "make_waypoint_qvalue", "train_waypoint_policy",
    "save_policy", "load_waypoint_policy", "evaluate_tracking", "tracking_errors",
    "waypoint_action", "waypoint_observation", "SHIPPED_WEIGHTS", "HELD_OUT_SEED", "VALIDATION_SEED",
]

#: Where ``stage=waypoint waypoint.ship=true`` writes and :func:`load_waypoint_policy` reads.
SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "waypoint.pt"
#: Goal paths for the reported tracking error; training (env seed = the run's seed) and the
#: model selection during training (:data:`VALIDATION_SEED`) never draw them.
HELD_OUT_SEED = 1_000_003
VALIDATION_SEED = 999_983
#: Observation scale: (goal rel. position, goal rel. velocity, u, v, r) times these.
DEFAULT_OBS_SCALE = (1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 2.0)
FORMAT_VERSION = 1


@dataclass
class WaypointTrainConfig:
    """SAC hyper-parameters and the task (``task``) of the point-reaching policy.

    The defaults are those of the shipped weights (about 14 min on one CPU thread).
    """

    task: WaypointConfig = field(default_factory=WaypointConfig)
    total_frames: int = 150_016  # env steps (a multiple of frames_per_batch)
    num_envs: int = 32
    frames_per_batch: int = 256  # collector batch (num_envs x steps)
    init_random_frames: int = 10_240  # uniform random actions before the first update
    updates_per_batch: int = 64  # gradient steps per collected batch
    batch_size: int = 256
    buffer_size: int = 1_000_000
    hidden: List[int] = field(default_factory=lambda: [256, 256])  # noqa: UP006
    obs_scale: List[float] = field(default_factory=lambda: list(DEFAULT_OBS_SCALE))  # noqa: UP006
    fine_gain: float = 2.0  # 1/m: extra tanh(fine_gain * goal rel. position) inputs; 0 = none
    mirror: bool = True  # also store every transition reflected y -> -y (the task's symmetry)
    # potential-based shaping in the SAC targets only: r + k (d - gamma d'), d = AUV-goal
    # distance (Ng et al. 1999: the optimal policy is unchanged; approaching pays at once)
    progress_shaping: float = 5.0
    # the deployed actor may be an exponential moving average of the trained one's weights
    # (smooths SAC's step-to-step oscillation); validation picks the better of the two
    ema_decay: float = 0.999  # per gradient step; 0 = no EMA
    lr_actor: float = 3e-4
    lr_critic: float = 3e-4
    lr_alpha: float = 3e-4
    lr_final_fraction: float = 1.0  # actor/critic learning rates decay linearly to this fraction
    gamma: float = 0.97  # 0.99 trained less stably here, 0.98 no better
    tau: float = 0.005  # SoftUpdate: target <- (1 - tau) target + tau online
    alpha_init: float = 0.1
    target_entropy: float = -2.0  # of the 2-D action ("auto" = -2); lower = less exploration
    grad_clip: float = 10.0
    eval_every: int = 10_000  # frames between validations (the best checkpoint is kept)
    eval_paths: int = 16  # validation paths (VALIDATION_SEED)
    num_threads: int = 1

    def __post_init__(self) -> None:
        for name in ("total_frames", "num_envs", "frames_per_batch", "batch_size", "buffer_size",
                     "eval_paths", "num_threads"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if self.frames_per_batch % self.num_envs:
            raise ValueError(f"frames_per_batch ({self.frames_per_batch}) must be a multiple of "
                             f"num_envs ({self.num_envs})")
        if self.updates_per_batch < 0 or self.init_random_frames < 0 or self.eval_every < 0:
            raise ValueError("updates_per_batch, init_random_frames and eval_every must be >= 0")
        if len(self.obs_scale) != OBS_DIM:
            raise ValueError(f"obs_scale needs {OBS_DIM} entries, got {len(self.obs_scale)}")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"gamma and tau must be in (0, 1], got {self.gamma}, {self.tau}")


# --------------------------------------------------------------------------- networks
class _Affine(nn.Module):
    """``x * scale + shift`` with fixed (saved) buffers."""

    def __init__(self, scale, shift=None):
        super().__init__()
        scale = torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.clone())
        self.register_buffer("shift", torch.zeros_like(scale) if shift is None
                             else torch.as_tensor(shift, dtype=torch.float32).clone())

    def forward(self, x):
        return x * self.scale + self.shift


class _Features(nn.Module):
    """The network's input: the observation times ``scale``, plus ``tanh(fine_gain * p)`` of the
    goal's relative position ``p`` (a fine-resolution copy near the goal; none when 0)."""

    def __init__(self, scale, fine_gain: float = 0.0):
        super().__init__()
        self.affine = _Affine(scale)
        self.fine_gain = float(fine_gain)
        self.size = OBS_DIM + (2 if self.fine_gain > 0 else 0)

    def forward(self, obs):
        x = self.affine(obs)
        if self.fine_gain > 0:
            x = torch.cat((x, torch.tanh(self.fine_gain * obs[..., :2])), dim=-1)
        return x


class _QNet(nn.Module):
    def __init__(self, obs_scale, act_low, act_high, hidden, fine_gain=0.0):
        super().__init__()
        self.obs = _Features(obs_scale, fine_gain)
        half = (act_high - act_low) / 2.0  # actions to [-1, 1]
        self.act = _Affine(1.0 / half, -(act_low + half) / half)
        self.mlp = MLP(in_features=self.obs.size + 2, out_features=1, num_cells=list(hidden),
                       activation_class=nn.ReLU)

    def forward(self, observation, action):
        return self.mlp(torch.cat((self.obs(observation), self.act(action)), dim=-1))


def _bounds(env_cfg: EnvConfig):
    return torch.tensor([0.0, -env_cfg.omega_max]), torch.tensor([env_cfg.v_max, env_cfg.omega_max])


def make_waypoint_actor(
    env_cfg: EnvConfig | None = None, hidden=(256, 256), obs_scale=DEFAULT_OBS_SCALE, fine_gain: float = 0.0,
) -> ProbabilisticActor:
    """``ProbabilisticActor``: ``"observation"`` -> MLP -> ``TanhNormal`` over ``[v, omega]``."""
    env_cfg = env_cfg or EnvConfig()
    low, high = _bounds(env_cfg)
    feats = _Features(obs_scale, fine_gain)
    net = nn.Sequential(
        feats,
        MLP(in_features=feats.size, out_features=4, num_cells=list(hidden), activation_class=nn.ReLU),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module, in_keys=["loc", "scale"], out_keys=["action"],
        spec=Bounded(low=low, high=high, shape=(2,)), distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high}, default_interaction_type=ExplorationType.RANDOM,
    )


def make_waypoint_qvalue(
    env_cfg: EnvConfig | None = None, hidden=(256, 256), obs_scale=DEFAULT_OBS_SCALE, fine_gain: float = 0.0,
) -> ValueOperator:
    """``ValueOperator``: ``("observation", "action")`` -> Q."""
    env_cfg = env_cfg or EnvConfig()
    low, high = _bounds(env_cfg)
    return ValueOperator(_QNet(obs_scale, low, high, hidden, fine_gain), in_keys=["observation", "action"])


#: The task is symmetric under the reflection y -> -y: these observation / action entries flip.
_MIRROR_OBS = torch.tensor([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0])
_MIRROR_ACT = torch.tensor([1.0, -1.0])


def _shaped(data, k: float, gamma: float):
    """``reward + k (d - gamma d')`` with ``d`` the distance in ``observation`` (potential ``-k d``;
    the next state's potential is kept on terminal steps too, so getting lost never pays)."""
    d = torch.linalg.vector_norm(data["observation"][..., :2], dim=-1, keepdim=True)
    d_next = torch.linalg.vector_norm(data["next", "observation"][..., :2], dim=-1, keepdim=True)
    data.set(("next", "reward"), data["next", "reward"] + k * (d - gamma * d_next))
    return data


def _mirrored(data):
    """The transitions reflected about the AUV's x axis (the same rewards and dones)."""
    out = data.clone(False)
    out.set("observation", data["observation"] * _MIRROR_OBS)
    out.set(("next", "observation"), data["next", "observation"] * _MIRROR_OBS)
    out.set("action", data["action"] * _MIRROR_ACT)
    return out


# --------------------------------------------------------------------------- evaluation
@torch.no_grad()
def tracking_errors(
    actor, n_paths: int = 16, seed: int = HELD_OUT_SEED, steps: int | None = None,
    transient: float = 5.0, task: WaypointConfig | None = None, env_cfg: EnvConfig | None = None,
    dynamics: FossenParams | None = None,
) -> torch.Tensor:
    """``[n_paths]`` mean AUV-goal distance (m) after ``transient`` s, deterministic actions.

    Each path runs ``steps`` control steps (default ``task.max_steps``) without resets or
    termination, so a lost goal counts with its full distance.
    """
    task = copy.deepcopy(task or WaypointConfig())
    task.terminate_distance = 0.0
    if steps is not None:
        task.max_steps = int(steps)
    env = WaypointEnv(num_envs=n_paths, cfg=task, env_cfg=env_cfg, dynamics=dynamics, seed=seed)
    skip = int(round(transient / env.dt))
    if skip >= env.max_steps:
        raise ValueError(f"transient {transient} s leaves no steps of the {env.max_steps}-step paths")
    td = env.reset()
    total = torch.zeros(n_paths)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(env.max_steps):
            td = env.step(actor(td))["next"]
            if t + 1 > skip:
                total += torch.linalg.vector_norm(td["goal_position"] - td["position"], dim=-1)
    return total / (env.max_steps - skip)


def evaluate_tracking(actor, n_paths: int = 16, seed: int = HELD_OUT_SEED, **kwargs) -> float:
    """Mean tracking error (m) over ``n_paths`` held-out goal paths (see :func:`tracking_errors`)."""
    return float(tracking_errors(actor, n_paths, seed, **kwargs).mean())


@torch.no_grad()
def waypoint_action(actor, auv_eta, auv_nu, goal_pos, goal_vel, deterministic: bool = True) -> torch.Tensor:
    """``[..., 2]`` command ``[v, omega]`` of ``actor`` for AUVs at ``auv_eta`` ``[..., 3]`` /
    ``auv_nu`` ``[..., 3]`` towards goals at ``goal_pos`` / ``goal_vel`` ``[..., 2]`` (world)."""
    obs = waypoint_observation(auv_eta, auv_nu, goal_pos, goal_vel)
    td = TensorDict({"observation": obs.reshape(-1, OBS_DIM)}, batch_size=[obs[..., 0].numel()])
    kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(kind):
        action = actor(td)["action"]
    return action.reshape(*obs.shape[:-1], 2)


# --------------------------------------------------------------------------- training
def _as_train_config(cfg) -> WaypointTrainConfig:
    if isinstance(cfg, WaypointTrainConfig):
        return cfg
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_object(cfg)
        if isinstance(cfg, WaypointTrainConfig):
            return cfg
    cfg = dict(cfg)
    task = cfg.pop("task", {})
    task = task if isinstance(task, WaypointConfig) else WaypointConfig(**dict(task))
    return WaypointTrainConfig(task=task, **cfg)


@restores_torch_threads
def train_waypoint_policy(
    cfg: WaypointTrainConfig | Any | None = None,
    *,
    seed: int = 0,
    env_cfg: EnvConfig | None = None,
    dynamics: FossenParams | None = None,
    logger=None,
    progress: bool = False,
) -> tuple[ProbabilisticActor, dict]:
    """Train the point-reaching policy with SAC; returns ``(actor, metrics)``.

    ``cfg`` is a :class:`WaypointTrainConfig` (or a dict / DictConfig of one).  ``seed`` seeds
    the networks, the exploration noise and the training env's goal paths, so config + seed
    reproduce a run (on one thread).  ``logger`` (a TorchRL logger) gets the scalars; with
    ``progress`` a tqdm bar shows the return and the validation tracking error.  The returned
    actor is the checkpoint with the lowest tracking error on the validation paths.
    """
    cfg = _as_train_config(cfg or WaypointTrainConfig())
    env_cfg = env_cfg or EnvConfig()
    dynamics = dynamics or FossenParams()
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(seed)
    t_start = time.perf_counter()

    env = WaypointEnv(num_envs=cfg.num_envs, cfg=cfg.task, env_cfg=env_cfg, dynamics=dynamics, seed=seed)
    actor = make_waypoint_actor(env_cfg, cfg.hidden, cfg.obs_scale, cfg.fine_gain)
    qvalue = make_waypoint_qvalue(env_cfg, cfg.hidden, cfg.obs_scale, cfg.fine_gain)
    ema_actor = copy.deepcopy(actor) if cfg.ema_decay > 0 else None
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", alpha_init=cfg.alpha_init,
                   target_entropy=cfg.target_entropy, action_spec=actor.spec)
    loss.make_value_estimator(gamma=cfg.gamma)
    target = SoftUpdate(loss, tau=cfg.tau)
    actor_params = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    if ema_actor is not None:
        live, ema = list(actor.parameters()), list(ema_actor.parameters())
    critic_params = [p for p in loss.qvalue_network_params.values(True, True) if p.requires_grad]
    optims = (torch.optim.Adam(actor_params, lr=cfg.lr_actor), torch.optim.Adam(critic_params, lr=cfg.lr_critic),
              torch.optim.Adam([loss.log_alpha], lr=cfg.lr_alpha))
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(min(cfg.buffer_size, cfg.total_frames * (2 if cfg.mirror else 1))),
        batch_size=cfg.batch_size,
    )
    collector = Collector(
        env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=cfg.total_frames,
        init_random_frames=cfg.init_random_frames, auto_register_policy_transforms=False,
    )
    keys = ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
            ("next", "terminated")]
    task_kw = {"task": cfg.task, "env_cfg": env_cfg, "dynamics": dynamics}

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.total_frames, unit="frame", dynamic_ncols=True)
    frames, updates, next_eval = 0, 0, cfg.eval_every
    best_err, best_state, best_frames, best_is_ema = math.inf, None, 0, False
    history: list[dict] = []
    ep_return = torch.zeros(cfg.num_envs)
    recent_returns: list[float] = []
    last_losses: dict[str, float] = {}
    try:
        for data in collector:
            data = data.reshape(-1)  # [num_envs * steps], env-major: order does not matter here
            frames += data.numel()
            stored = data.select(*keys)
            if cfg.progress_shaping:
                stored = _shaped(stored, cfg.progress_shaping, cfg.gamma)
            buffer.extend(torch.cat((stored, _mirrored(stored))) if cfg.mirror else stored)
            # episode returns, for the bar
            rew = data["next", "reward"].view(cfg.num_envs, -1)
            done = data["next", "done"].view(cfg.num_envs, -1)
            for t in range(rew.shape[1]):
                ep_return += rew[:, t]
                d = done[:, t]
                if d.any():
                    recent_returns.extend(ep_return[d].tolist())
                    ep_return[d] = 0.0
            recent_returns = recent_returns[-50:]
            if frames >= cfg.init_random_frames:
                if cfg.lr_final_fraction != 1.0:
                    span = max(1, cfg.total_frames - cfg.init_random_frames)
                    progress_frac = min(1.0, (frames - cfg.init_random_frames) / span)
                    scale = 1.0 - (1.0 - cfg.lr_final_fraction) * progress_frac
                    for opt, lr in zip(optims[:2], (cfg.lr_actor, cfg.lr_critic), strict=True):
                        for group in opt.param_groups:
                            group["lr"] = lr * scale
                for _ in range(cfg.updates_per_batch):
                    out = loss(buffer.sample())
                    for opt in optims:
                        opt.zero_grad(set_to_none=True)
                    (out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]).backward()
                    torch.nn.utils.clip_grad_norm_(critic_params, cfg.grad_clip)
                    torch.nn.utils.clip_grad_norm_(actor_params, cfg.grad_clip)
                    for opt in optims:
                        opt.step()
                    target.step()
                    if ema_actor is not None:
                        with torch.no_grad():
                            torch._foreach_lerp_(ema, live, 1.0 - cfg.ema_decay)
                    updates += 1
                last_losses = {k: float(out[k].detach()) for k in ("loss_qvalue", "loss_actor", "alpha", "entropy")} \
                    if cfg.updates_per_batch else {}
                collector.update_policy_weights_()
            row: dict[str, float] = {}
            if cfg.eval_every and (frames >= next_eval or frames >= cfg.total_frames) and updates:
                next_eval += cfg.eval_every
                candidates = [actor] if ema_actor is None else [actor, ema_actor]
                errs = [evaluate_tracking(a, cfg.eval_paths, VALIDATION_SEED, **task_kw) for a in candidates]
                row["val_tracking_error"] = errs[0]
                if ema_actor is not None:
                    row["val_tracking_error_ema"] = errs[1]
                i = min(range(len(errs)), key=errs.__getitem__)
                if errs[i] < best_err:
                    best_err, best_frames = errs[i], frames
                    best_state = copy.deepcopy(candidates[i].state_dict())
                    best_is_ema = i == 1
            if recent_returns:
                row["episode_return"] = sum(recent_returns) / len(recent_returns)
            row.update(last_losses)
            if logger is not None:
                for k, v in row.items():
                    logger.log_scalar(k, v, step=frames)
            if row:
                history.append({"frames": frames, **row})
            if bar is not None:
                bar.update(data.numel())
                post = {}
                if "episode_return" in row:
                    post["return"] = f"{row['episode_return']:.1f}"
                if math.isfinite(best_err):
                    post["val_err"] = f"{best_err:.3f}m"
                bar.set_postfix(post, refresh=False)
    finally:
        collector.shutdown()
        if bar is not None:
            bar.close()
    if best_state is not None:
        actor.load_state_dict(best_state)
    metrics = {
        "frames": frames, "updates": updates, "wall_s": time.perf_counter() - t_start,
        "val_tracking_error": best_err if math.isfinite(best_err) else None, "best_frames": best_frames,
        "best_is_ema": best_is_ema,
        "history": history,
    }
    return actor, metrics


# --------------------------------------------------------------------------- files
def save_policy(path, actor: ProbabilisticActor, meta: dict) -> Path:
    """Write ``{"format", "state_dict", "meta"}`` to ``path`` atomically (temp name + rename).

    ``meta`` should hold ``train`` (asdict of the :class:`WaypointTrainConfig`), ``env`` (the
    :class:`EnvConfig` fields), ``dynamics``, ``seed`` and the measured ``tracking_error``.
    """
    path = Path(path)
    state = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    with atomic_path(path) as tmp:
        # plain data only (the env config's choices as strings): the file is read with weights_only=True
        torch.save({"format": FORMAT_VERSION, "state_dict": state, "meta": to_plain(meta)}, tmp)
    return path


def policy_meta(cfg: WaypointTrainConfig, env_cfg: EnvConfig, dynamics: FossenParams, seed: int, **extra) -> dict:
    """The record saved with the weights (enough to rebuild and re-train them)."""
    return {"train": asdict(cfg), "env": asdict(env_cfg), "dynamics": asdict(dynamics), "seed": int(seed),
            "obs_scale": list(cfg.obs_scale), "obs_dim": OBS_DIM, **extra}


def load_waypoint_policy(path=None) -> ProbabilisticActor:
    """The point-reaching actor saved at ``path`` (default: the shipped :data:`SHIPPED_WEIGHTS`).

    The returned actor carries its record as ``actor.meta`` (train config, env config, seed,
    ``tracking_error`` in m measured on held-out paths).
    """
    path = Path(path) if path is not None else SHIPPED_WEIGHTS
    if not path.is_file():
        raise FileNotFoundError(f"no waypoint policy at {path}; run `python -m fisher_rl stage=waypoint waypoint.ship=true`")
    blob = torch.load(path, map_location="cpu", weights_only=True)
    if blob.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: unknown waypoint policy format {blob.get('format')!r}")
    meta = blob["meta"]
    env_cfg = EnvConfig(**{k: v for k, v in meta["env"].items() if k != "reward"})
    actor = make_waypoint_actor(env_cfg, meta["train"]["hidden"], meta["obs_scale"], meta["train"].get("fine_gain", 0.0))
    actor.load_state_dict(blob["state_dict"])
    actor.eval()
    actor.meta = meta
    return actor
