"""The sim2sim expert's point-reaching policy: SAC in :class:`~fisher_rl.envs.waypoint.WaypointEnv`.

docs/references.md §4.1, step 2: one AUV, in the real simulator without obstacles, learns to follow
a moving goal point (reward ``-distance - velocity MSE``); each AUV of the multi-agent task then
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

Training (``stage=waypoint``, :mod:`fisher_rl.algos.waypoint_sac` on the one Trainer) is plain
TorchRL SAC (``SACLoss`` with two Q-nets, ``SoftUpdate``, a ``Collector`` over the batched env, a
replay buffer); the policy is fully learned (no pursuit law inside).  What lets it track the goal
closely within a small CPU budget:

* mirror augmentation: every transition is also stored reflected about the AUV's x axis;
* fine inputs: ``tanh(2 p)`` of the goal's relative position next to the scaled observation;
* potential-based shaping ``k (d - gamma d')`` in the SAC targets (optimal policy unchanged);
* ``gamma = 0.97``;
* an EMA of the actor's weights, and the checkpoint with the lowest error on validation paths
  (:data:`VALIDATION_SEED`, never the held-out :data:`HELD_OUT_SEED`) is the one kept.
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from ..config import EnvConfig
from ..envs.waypoint import OBS_DIM, WaypointConfig, WaypointEnv, waypoint_observation
from ..sim.dynamics import FossenParams
from ..utils.io import atomic_path
from ..utils.torch_files import to_plain

__all__ = [
    "make_waypoint_actor",
    "make_waypoint_qvalue",
    "save_policy",
    "load_waypoint_policy",
    "evaluate_tracking",
    "tracking_errors",
    "waypoint_action",
    "waypoint_observation",
    "mirrored",
    "shaped",
    "SHIPPED_WEIGHTS",
    "HELD_OUT_SEED",
    "VALIDATION_SEED",
    "DEFAULT_OBS_SCALE",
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


# --------------------------------------------------------------------------- networks
class _Affine(nn.Module):
    """``x * scale + shift`` with fixed (saved) buffers."""

    def __init__(self, scale, shift=None):
        super().__init__()
        scale = torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.clone())
        self.register_buffer(
            "shift",
            torch.zeros_like(scale)
            if shift is None
            else torch.as_tensor(shift, dtype=torch.float32).clone(),
        )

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
        self.mlp = MLP(
            in_features=self.obs.size + 2,
            out_features=1,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )

    def forward(self, observation, action):
        return self.mlp(torch.cat((self.obs(observation), self.act(action)), dim=-1))


def _bounds(env_cfg: EnvConfig | None, bounds=None):
    """The command box: ``bounds`` (``(low, high)``) when given, else ``env_cfg``'s
    (default: EnvConfig())."""
    if bounds is not None:
        return tuple(torch.as_tensor(b, dtype=torch.float32).cpu() for b in bounds)
    env_cfg = env_cfg or EnvConfig()
    return torch.tensor([0.0, -env_cfg.omega_max]), torch.tensor([env_cfg.v_max, env_cfg.omega_max])


def make_waypoint_actor(
    env_cfg: EnvConfig | None = None,
    hidden=(256, 256),
    obs_scale=DEFAULT_OBS_SCALE,
    fine_gain: float = 0.0,
    bounds=None,
) -> ProbabilisticActor:
    """``ProbabilisticActor``: ``"observation"`` -> MLP -> ``TanhNormal`` over ``[v, omega]`` in the
    box of ``bounds`` (``(low, high)``) or of ``env_cfg``."""
    low, high = _bounds(env_cfg, bounds)
    feats = _Features(obs_scale, fine_gain)
    net = nn.Sequential(
        feats,
        MLP(
            in_features=feats.size, out_features=4, num_cells=list(hidden), activation_class=nn.ReLU
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        spec=Bounded(low=low, high=high, shape=(2,)),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        default_interaction_type=ExplorationType.RANDOM,
    )


def make_waypoint_qvalue(
    env_cfg: EnvConfig | None = None,
    hidden=(256, 256),
    obs_scale=DEFAULT_OBS_SCALE,
    fine_gain: float = 0.0,
    bounds=None,
) -> ValueOperator:
    """``ValueOperator``: ``("observation", "action")`` -> Q."""
    low, high = _bounds(env_cfg, bounds)
    return ValueOperator(
        _QNet(obs_scale, low, high, hidden, fine_gain), in_keys=["observation", "action"]
    )


#: The task is symmetric under the reflection y -> -y: these observation / action entries flip.
_MIRROR_OBS = torch.tensor([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0])
_MIRROR_ACT = torch.tensor([1.0, -1.0])


def shaped(data, k: float, gamma: float):
    """``reward + k (d - gamma d')`` with ``d`` the distance in ``observation`` (potential ``-k d``;
    the next state's potential is kept on terminal steps too, so getting lost never pays)."""
    d = torch.linalg.vector_norm(data["observation"][..., :2], dim=-1, keepdim=True)
    d_next = torch.linalg.vector_norm(data["next", "observation"][..., :2], dim=-1, keepdim=True)
    data.set(("next", "reward"), data["next", "reward"] + k * (d - gamma * d_next))
    return data


def mirrored(data):
    """The transitions reflected about the AUV's x axis (the same rewards and dones)."""
    out = data.clone(False)
    out.set("observation", data["observation"] * _MIRROR_OBS)
    out.set(("next", "observation"), data["next", "observation"] * _MIRROR_OBS)
    out.set("action", data["action"] * _MIRROR_ACT)
    return out


# --------------------------------------------------------------------------- evaluation
@torch.no_grad()
def tracking_errors(
    actor,
    n_paths: int = 16,
    seed: int = HELD_OUT_SEED,
    steps: int | None = None,
    transient: float = 5.0,
    task: WaypointConfig | None = None,
    env_cfg: EnvConfig | None = None,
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
        raise ValueError(
            f"transient {transient} s leaves no steps of the {env.max_steps}-step paths"
        )
    td = env.reset()
    total = torch.zeros(n_paths)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(env.max_steps):
            td = env.step(actor(td))["next"]
            if t + 1 > skip:
                total += torch.linalg.vector_norm(td["goal_position"] - td["position"], dim=-1)
    return total / (env.max_steps - skip)


def evaluate_tracking(actor, n_paths: int = 16, seed: int = HELD_OUT_SEED, **kwargs) -> float:
    """Mean tracking error (m) over ``n_paths`` held-out goal paths (see
    :func:`tracking_errors`)."""
    return float(tracking_errors(actor, n_paths, seed, **kwargs).mean())


@torch.no_grad()
def waypoint_action(
    actor, auv_eta, auv_nu, goal_pos, goal_vel, deterministic: bool = True
) -> torch.Tensor:
    """``[..., 2]`` command ``[v, omega]`` of ``actor`` for AUVs at ``auv_eta`` ``[..., 3]`` /
    ``auv_nu`` ``[..., 3]`` towards goals at ``goal_pos`` / ``goal_vel`` ``[..., 2]`` (world)."""
    obs = waypoint_observation(auv_eta, auv_nu, goal_pos, goal_vel)
    td = TensorDict({"observation": obs.reshape(-1, OBS_DIM)}, batch_size=[obs[..., 0].numel()])
    kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(kind):
        action = actor(td)["action"]
    return action.reshape(*obs.shape[:-1], 2)


# --------------------------------------------------------------------------- files
def save_policy(path, actor: ProbabilisticActor, meta: dict) -> Path:
    """Write ``{"format", "state_dict", "meta"}`` to ``path`` atomically (temp name + rename).

    ``meta`` should hold ``train`` (the algorithm's and the experiment's settings and the task),
    ``env`` (the :class:`EnvConfig` fields), ``dynamics``, ``seed``, ``obs_scale`` and the measured
    ``tracking_error``.
    """
    path = Path(path)
    state = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    with atomic_path(path) as tmp:
        # plain data only (the env config's choices as strings): the file is
        # read with weights_only=True
        torch.save({"format": FORMAT_VERSION, "state_dict": state, "meta": to_plain(meta)}, tmp)
    return path


def load_waypoint_policy(path=None) -> ProbabilisticActor:
    """The point-reaching actor saved at ``path`` (default: the shipped :data:`SHIPPED_WEIGHTS`).

    The returned actor carries its record as ``actor.meta`` (train config, env config, seed,
    ``tracking_error`` in m measured on held-out paths).
    """
    path = Path(path) if path is not None else SHIPPED_WEIGHTS
    if not path.is_file():
        raise FileNotFoundError(
            f"no waypoint policy at {path}; run `python -m fisher_rl "
            "stage=waypoint waypoint.ship=true`"
        )
    blob = torch.load(path, map_location="cpu", weights_only=True)
    if blob.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: unknown waypoint policy format {blob.get('format')!r}")
    meta = blob["meta"]
    env_cfg = EnvConfig(**{k: v for k, v in meta["env"].items() if k != "reward"})
    actor = make_waypoint_actor(
        env_cfg, meta["train"]["hidden"], meta["obs_scale"], meta["train"].get("fine_gain", 0.0)
    )
    actor.load_state_dict(blob["state_dict"])
    actor.eval()
    actor.meta = meta
    return actor
