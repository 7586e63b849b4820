"""The batched multi-AUV target-tracking environment (TorchRL ``EnvBase``).

``batch_size = [num_envs]``; per-AUV entries live in the ``"agents"`` group with shape
``[num_envs, n_agents]``.  Keys (all float32 unless said):

==============================  ===================  ==========================================
key                             shape                meaning
==============================  ===================  ==========================================
``("agents", "observation")``   ``[B, N, obs]``      eq. 10, see :mod:`~fisher_rl.envs.observation`
``("agents", "action")``        ``[B, N, 2]``        ``[v, omega]`` command, clipped to bounds
``("agents", "reward")``        ``[B, N, 1]``        eq. 15 (the chosen reward setting)
``("agents", "position")``      ``[B, N, 2]``        world position (m)
``("agents", "heading")``       ``[B, N, 1]``        world yaw psi (rad, [-pi, pi))
``("agents", "velocity")``      ``[B, N, 3]``        body velocity ``[u, v, r]``
``("target", "position")``      ``[B, 2]``           world position of the target
``("target", "velocity")``      ``[B, 2]``           world velocity of the target
``"time"``                      ``[B, 1]``           seconds since the episode started
``"done"``/``"terminated"``/    ``[B, 1]`` bool      truncated at the end of the target path;
``"truncated"``                                      terminated on collision or a lost target
==============================  ===================  ==========================================

All state lives in tensors on ``device``; partial resets use the ``"_reset"`` mask and
``torch.where`` (no Python loop over envs).
"""

from __future__ import annotations

import math
from dataclasses import fields

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from ..config import EnvConfig, RewardConfig
from ..sim.controller import ControllerGains
from ..sim.dynamics import FossenParams, wrap_angle
from ..sim.scenario import Scenario
from ..sim.sonar import SonarParams, communication_range, detection_radius
from ..sim.vehicle import VehicleModel
from ..utils.validation import check_device, check_int
from .geometry import others_index
from .kernel import TrackingKernel
from .observation import observation_size
from .rewards import reward_weights
from .scenarios import build_scenario

__all__ = ["TrackingEnv", "make_env"]


class TrackingEnv(EnvBase):
    """N AUVs track a moving target through a scenario's obstacles (see module docstring)."""

    batch_locked = True

    def __init__(
        self,
        scenario: Scenario,
        n_agents: int = 2,
        num_envs: int = 1,
        cfg: EnvConfig | None = None,
        dynamics: FossenParams | None = None,
        seed: int | None = 0,
        device="cpu",
    ):
        device = check_device(device)
        check_int("n_agents", n_agents, 2)
        check_int("num_envs", num_envs, 1)
        cfg = cfg or EnvConfig()
        _validate_env_cfg(cfg)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.cfg = cfg
        self.n_agents = n_agents
        self.num_envs = num_envs
        self.scenario = scenario.to(self.device)
        self.params = dynamics or FossenParams()
        self.gains = ControllerGains(cfg.k_u, cfg.k_r, cfg.max_surge_force, cfg.max_yaw_moment)
        self.sonar = SonarParams(
            cfg.source_level,
            cfg.target_strength,
            cfg.directivity_index,
            cfg.detection_threshold,
            cfg.noise_level,
            cfg.frequency_khz,
        )
        self.reward_cfg: RewardConfig = cfg.reward
        reward_weights(cfg.reward.setting)  # validate early
        self.detection_radius = detection_radius(**self.sonar.__dict__)
        self.comm_range = communication_range(**self.sonar.__dict__)
        self.dt = float(cfg.dt)
        # a slower (jittered) target needs longer to finish the path, unless the scenario
        # fixes the episode length itself
        stretch = 1.0 if scenario.explicit_max_steps else 1.0 / (1.0 - cfg.speed_jitter)
        self.max_steps = int(math.ceil(scenario.max_steps * stretch))
        self.obs_dim = observation_size(n_agents, cfg.n_obstacles_observed)
        self._act_low = torch.tensor([0.0, -cfg.omega_max], device=self.device)
        self._act_high = torch.tensor([cfg.v_max, cfg.omega_max], device=self.device)
        self.kernel = TrackingKernel(
            model=VehicleModel.build(self.params, self.gains, self.device),
            path=self.scenario.path,
            obstacles=self.scenario.obstacles,
            others=others_index(n_agents, self.device),
            sonar=self.sonar,
            reward=self.reward_cfg,
            detection_radius=self.detection_radius,
            comm_range=self.comm_range,
            dt=self.dt,
            substeps=cfg.substeps,
            act_low=self._act_low,
            act_high=self._act_high,
            n_obstacles_observed=cfg.n_obstacles_observed,
            mask_undetected_target=cfg.mask_undetected_target,
            collision_distance=cfg.collision_distance,
            lost_target_timeout=cfg.lost_target_timeout,
            max_steps=self.max_steps,
            compile=cfg.compile,
        )
        self._make_specs()
        self._alloc_state()
        self.set_seed(seed)

    @property
    def action_low(self) -> torch.Tensor:
        """``[2]``: the smallest command ``[v, omega]`` of every AUV (the
        action spec's lower bound)."""
        return self._act_low

    @property
    def action_high(self) -> torch.Tensor:
        """``[2]``: the largest command ``[v, omega]`` of every AUV."""
        return self._act_high

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, dev = self.num_envs, self.n_agents, self.device
        agents_obs = Composite(
            observation=Unbounded(shape=(b, n, self.obs_dim), device=dev),
            position=Unbounded(shape=(b, n, 2), device=dev),
            heading=Unbounded(shape=(b, n, 1), device=dev),
            velocity=Unbounded(shape=(b, n, 3), device=dev),
            shape=(b, n),
            device=dev,
        )
        target = Composite(
            position=Unbounded(shape=(b, 2), device=dev),
            velocity=Unbounded(shape=(b, 2), device=dev),
            shape=(b,),
            device=dev,
        )
        self.observation_spec = Composite(
            agents=agents_obs,
            target=target,
            time=Unbounded(shape=(b, 1), device=dev),
            shape=(b,),
            device=dev,
        )
        low = self._act_low.expand(b, n, 2)
        high = self._act_high.expand(b, n, 2)
        self.action_spec = Composite(
            agents=Composite(
                action=Bounded(low=low, high=high, shape=(b, n, 2), device=dev),
                shape=(b, n),
                device=dev,
            ),
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(
                reward=Unbounded(shape=(b, n, 1), device=dev), shape=(b, n), device=dev
            ),
            shape=(b,),
            device=dev,
        )
        done = Composite(
            done=Unbounded(shape=(b, 1), dtype=torch.bool, device=dev),
            terminated=Unbounded(shape=(b, 1), dtype=torch.bool, device=dev),
            truncated=Unbounded(shape=(b, 1), dtype=torch.bool, device=dev),
            shape=(b,),
            device=dev,
        )
        self.done_spec = done

    def _alloc_state(self) -> None:
        b, n, dev = self.num_envs, self.n_agents, self.device
        self._eta = torch.zeros(b, n, 3, device=dev)
        self._eta[..., :2] = self.scenario.auv_starts().to(dev)
        self._nu = torch.zeros(b, n, 3, device=dev)
        self._s = torch.zeros(b, device=dev)  # target arclength along its path
        self._speed = torch.full((b,), self.scenario.target_speed, device=dev)
        self._lost = torch.zeros(b, device=dev)  # seconds without any AUV detecting the target
        self._steps = torch.zeros(b, device=dev)  # control steps since the reset (float)
        self._tgt, self._tgt_vel = self.kernel.target(self._s, self._speed)
        self._obs = torch.zeros(b, n, self.obs_dim, device=dev)
        self._start_cache = None  # (eta, obs, target, target velocity) of the fresh start

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device=self.device)
        # the team's start layout draws from a stream of its own, so switching it on changes no
        # other draw (start jitter, target speed, sensor noise keep their values)
        self.layout_rng = torch.Generator(device=self.device)
        if seed is None:
            self.rng.seed()
            self.layout_rng.seed()
        else:
            self.rng.manual_seed(int(seed))
            self.layout_rng.manual_seed(_layout_seed(int(seed)))

    _STATE = ("_eta", "_nu", "_s", "_speed", "_lost", "_steps", "_tgt", "_tgt_vel", "_obs")

    def simulation_state(self) -> dict:
        """Everything the envs are in (episodes in flight included) and their random streams: what
        a training checkpoint saves so that a resumed run continues every episode where it was."""
        state = {k: getattr(self, k).clone() for k in self._STATE}
        state["start_cache"] = (
            None if self._start_cache is None else [t.clone() for t in self._start_cache]
        )
        return {**state, **self.rng_states()}

    def load_simulation_state(self, state) -> None:
        for k in self._STATE:
            v = state[k]
            if v.shape != getattr(self, k).shape:
                raise ValueError(
                    f"env state {k} has shape {list(v.shape)}, this env's is "
                    f"{list(getattr(self, k).shape)} (another num_envs or number of AUVs)"
                )
            setattr(self, k, v.to(self.device).clone())
        cache = state.get("start_cache")
        self._start_cache = None if cache is None else tuple(t.to(self.device) for t in cache)
        self.set_rng_states(state)

    def rng_states(self) -> dict[str, torch.Tensor]:
        """The env's random streams (what a checkpoint saves to resume exactly)."""
        return {"env": self.rng.get_state(), "env_layout": self.layout_rng.get_state()}

    def set_rng_states(self, states) -> None:
        if "env" in states:
            self.rng.set_state(states["env"])
        if "env_layout" in states:
            self.layout_rng.set_state(states["env_layout"])

    # ------------------------------------------------------------------ dynamics
    def _start_state(self):
        """Fresh start states for every env; draws the same random numbers whatever the
        jitter settings, so one setting never shifts another's stream."""
        b, n, cfg, scen = self.num_envs, self.n_agents, self.cfg, self.scenario
        u = 2.0 * torch.rand((b, n * 3 + 1), generator=self.rng, device=self.device) - 1.0
        pos = self._layout(scen.auv_starts().to(self.device)) + cfg.start_jitter * u[
            :, : 2 * n
        ].view(b, n, 2)
        psi = scen.auv_heading + math.radians(cfg.heading_jitter_deg) * u[:, 2 * n : 3 * n]
        eta = torch.cat((pos, wrap_angle(psi).unsqueeze(-1)), dim=-1)
        speed = scen.target_speed * (1.0 + cfg.speed_jitter * u[:, -1])
        return eta, speed

    def _layout(self, starts: torch.Tensor) -> torch.Tensor:
        """``[B, N, 2]`` start positions: the nominal layout ``starts`` ``[N, 2]``, scaled by
        ``1 + layout_scale_jitter * u`` and turned by ``layout_rotation_deg * u'`` about the
        target's start, one draw per episode (the whole team moves together)."""
        b, cfg = self.num_envs, self.cfg
        u = 2.0 * torch.rand((b, 2), generator=self.layout_rng, device=self.device) - 1.0
        if cfg.layout_scale_jitter == 0 and cfg.layout_rotation_deg == 0:
            return starts.expand(b, *starts.shape)
        centre = self.scenario.target_start.to(self.device)
        scale = (1.0 + cfg.layout_scale_jitter * u[:, 0]).view(b, 1, 1)
        ang = math.radians(cfg.layout_rotation_deg) * u[:, 1]
        c, s = torch.cos(ang).view(b, 1), torch.sin(ang).view(b, 1)
        d = starts - centre  # [N, 2]
        # [B, N, 2]
        rot = torch.stack((c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]), dim=-1)
        return centre + scale * rot

    def _noise(self):
        if self.cfg.sensor_noise <= 0:
            return None
        shape = (self.num_envs, self.n_agents, 2 * self.n_agents, 2)
        return torch.randn(shape, generator=self.rng, device=self.device) * self.cfg.sensor_noise

    @property
    def _deterministic_start(self) -> bool:
        c = self.cfg
        return (
            c.start_jitter == 0
            and c.heading_jitter_deg == 0
            and c.speed_jitter == 0
            and c.sensor_noise == 0
            and c.layout_scale_jitter == 0
            and c.layout_rotation_deg == 0
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.num_envs
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if self._deterministic_start and mask is not None and self._start_cache is not None:
            # every fresh start is the same state: blend the cached one in, nothing to recompute
            eta0, obs0, tgt0, vel0 = self._start_cache
            m = mask.reshape(b)
            m3 = m.view(b, 1, 1)
            self._eta = torch.where(m3, eta0, self._eta)
            self._nu = self._nu.masked_fill(m3, 0.0)
            self._s, self._lost, self._steps = (
                x.masked_fill(m, 0.0) for x in (self._s, self._lost, self._steps)
            )
            self._tgt = torch.where(m.view(b, 1), tgt0, self._tgt)
            self._tgt_vel = torch.where(m.view(b, 1), vel0, self._tgt_vel)
            obs = torch.where(m3, obs0, self._obs)
        else:
            eta, speed = self._start_state()
            if mask is None:
                self._eta, self._speed = eta, speed
                self._nu = torch.zeros_like(self._nu)
                self._s, self._lost, self._steps = (torch.zeros_like(self._s) for _ in range(3))
            else:
                m = mask.reshape(b)
                self._eta = torch.where(m.view(b, 1, 1), eta, self._eta)
                self._nu = self._nu.masked_fill(m.view(b, 1, 1), 0.0)
                self._speed = torch.where(m, speed, self._speed)
                self._s, self._lost, self._steps = (
                    x.masked_fill(m, 0.0) for x in (self._s, self._lost, self._steps)
                )
            obs, _, self._tgt, self._tgt_vel = self.kernel.observe(
                self._eta, self._nu, self._s, self._speed, self._noise()
            )
            if mask is None and self._deterministic_start:
                self._start_cache = (self._eta[:1], obs[:1], self._tgt[:1], self._tgt_vel[:1])
        self._obs = obs
        zeros = torch.zeros(b, 1, dtype=torch.bool, device=self.device)
        return self._pack(obs, None, zeros, zeros, zeros)

    def _pack(self, obs, reward, done, terminated, truncated) -> TensorDict:
        """The output tensordict, built without per-key validation (shapes are ours)."""
        b, n, dev = self.num_envs, self.n_agents, self.device
        agents = {
            "observation": obs,
            "position": self._eta[..., :2],
            "heading": self._eta[..., 2:],
            "velocity": self._nu,
        }
        if reward is not None:
            agents["reward"] = reward.unsqueeze(-1)
        return TensorDict._new_unsafe(
            source={
                # _new_unsafe keeps batch_size as given: a torch.Size, or
                # numel()/reshape() fail later
                "agents": TensorDict._new_unsafe(
                    source=agents, batch_size=torch.Size((b, n)), device=dev
                ),
                "target": TensorDict._new_unsafe(
                    source={"position": self._tgt, "velocity": self._tgt_vel},
                    batch_size=torch.Size((b,)),
                    device=dev,
                ),
                "time": (self._steps * self.dt).unsqueeze(-1),
                "done": done,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=torch.Size((b,)),
            device=dev,
        )

    def _check_action(self, action: torch.Tensor) -> torch.Tensor:
        if action.shape != (self.num_envs, self.n_agents, 2):
            raise ValueError(
                f"('agents', 'action') must have shape {[self.num_envs, self.n_agents, 2]}, "
                f"got {list(action.shape)}"
            )
        if not bool(torch.isfinite(action).all()):
            env_i, agent_i = (~torch.isfinite(action).all(-1)).nonzero()[0].tolist()
            raise ValueError(
                f"non-finite action {action[env_i, agent_i].tolist()} for env "
                f"{env_i}, agent {agent_i}"
            )
        return action.to(self._eta.dtype)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get(("agents", "action")))
        old = (self._eta, self._nu, self._s, self._lost, self._steps)
        (eta, nu, s, lost, steps, obs, reward, tgt, tgt_vel, terminated, truncated) = (
            self.kernel.step(
                self._eta,
                self._nu,
                self._s,
                self._speed,
                self._lost,
                self._steps,
                action,
                self._noise(),
            )
        )
        partial = tensordict.get("_step", None)
        if partial is not None:  # envs outside the mask keep their state
            m = partial.reshape(self.num_envs)
            eta, nu, s, lost, steps, obs, tgt, tgt_vel = (
                torch.where(m.view(-1, *([1] * (new.dim() - 1))), new, prev)
                for new, prev in zip(
                    (eta, nu, s, lost, steps, obs, tgt, tgt_vel),
                    (*old, self._obs, self._tgt, self._tgt_vel),
                    strict=True,
                )
            )
        self._eta, self._nu, self._s, self._lost, self._steps = eta, nu, s, lost, steps
        self._tgt, self._tgt_vel, self._obs = tgt, tgt_vel, obs
        terminated, truncated = terminated.unsqueeze(-1), truncated.unsqueeze(-1)
        return self._pack(obs, reward, terminated | truncated, terminated, truncated)

    # ------------------------------------------------------------------ rendering
    def render(self, env_index: int = 0, trail: torch.Tensor | None = None):
        """An RGB array ``[H, W, 3]`` (uint8) of env ``env_index`` drawn with matplotlib."""
        from .render import render_state  # matplotlib only when an env is drawn (no import cycle)

        return render_state(self, env_index, trail)


def _validate_env_cfg(cfg: EnvConfig) -> None:
    if not cfg.dt > 0:
        raise ValueError(f"env.dt must be > 0, got {cfg.dt}")
    if not (isinstance(cfg.substeps, int) and cfg.substeps >= 1):
        raise ValueError(f"env.substeps must be an integer >= 1, got {cfg.substeps}")
    if not (cfg.v_max > 0 and cfg.omega_max > 0):
        raise ValueError(
            f"env.v_max and env.omega_max must be > 0, got {cfg.v_max}, {cfg.omega_max}"
        )
    if cfg.n_obstacles_observed < 0:
        raise ValueError(f"env.n_obstacles_observed must be >= 0, got {cfg.n_obstacles_observed}")
    for name in (
        "collision_distance",
        "lost_target_timeout",
        "sensor_noise",
        "start_jitter",
        "heading_jitter_deg",
        "speed_jitter",
        "layout_scale_jitter",
        "layout_rotation_deg",
    ):
        if getattr(cfg, name) < 0:
            raise ValueError(f"env.{name} must be >= 0, got {getattr(cfg, name)}")
    if cfg.speed_jitter >= 1:
        raise ValueError(f"env.speed_jitter must be < 1, got {cfg.speed_jitter}")
    if cfg.layout_scale_jitter >= 1:
        raise ValueError(f"env.layout_scale_jitter must be < 1, got {cfg.layout_scale_jitter}")
    if cfg.reward.team_aggregate not in ("min", "max"):
        raise ValueError(
            f"unknown reward team_aggregate {cfg.reward.team_aggregate!r}; expected 'min' or 'max'"
        )


def _layout_seed(seed: int) -> int:
    """The seed of the layout stream, a fixed function of the env's seed (never equal to it)."""
    return (seed * 0x9E3779B1 + 0x7F4A7C15) % (1 << 63)


_ENV_FIELDS = {f.name for f in fields(EnvConfig)}
_REWARD_FIELDS = {f.name for f in fields(RewardConfig)}


def make_env(
    scenario=1,
    num_envs: int = 1,
    n_agents: int = 2,
    seed: int | None = 0,
    device="cpu",
    reward: str | None = None,
    dynamics: FossenParams | dict | None = None,
    **overrides,
) -> TrackingEnv:
    """Build a :class:`TrackingEnv`.

    Args:
        scenario: an id of ``conf/scenarios`` (``1``-``4``, ``"2ccw"``), a YAML path or a config.
        reward: ``"cooperative"``, ``"mixed"`` or ``"split"`` (default: EnvConfig's).
        dynamics: :class:`FossenParams` or a dict of its fields.
        **overrides: any :class:`~fisher_rl.config.EnvConfig` or
            :class:`~fisher_rl.config.RewardConfig` field, e.g. ``substeps=4, d_safe=10``.

    A ``device`` this torch build or machine lacks is a ValueError naming it,
    before anything is built.
    """
    device = check_device(device)
    env_kw, reward_kw = {}, {}
    for k, v in overrides.items():
        if k in _ENV_FIELDS and k != "reward":
            env_kw[k] = v
        elif k in _REWARD_FIELDS:
            reward_kw[k] = v
        else:
            raise ValueError(f"make_env: unknown option {k!r}")
    if reward is not None:
        reward_kw["setting"] = reward
    rcfg = RewardConfig(**reward_kw)
    reward_weights(rcfg.setting)
    cfg = EnvConfig(**env_kw, reward=rcfg)
    _validate_env_cfg(cfg)
    if isinstance(dynamics, dict):
        dynamics = FossenParams(**dynamics)
    check_int("n_agents", n_agents, 2)
    scen = build_scenario(scenario, n_agents, cfg.dt)
    return TrackingEnv(
        scen,
        n_agents=n_agents,
        num_envs=num_envs,
        cfg=cfg,
        dynamics=dynamics,
        seed=seed,
        device=device,
    )
