"""Single-AUV point reaching: the environment the sim2sim expert's low-level policy learns in.

FISHER's expert generation (docs/references.md §4.1, step 2) trains one AUV, in the real simulator
(Fossen model + velocity controller, :func:`~fisher_rl.sim.vehicle.advance_vehicles`) and
without obstacles, to follow a moving goal point; each AUV of the multi-agent task later runs
that policy towards its APF point.  The goal here moves the way such a point does: along a
smooth random path with a slowly changing speed (0 to ``goal_speed_max``, occasional stops) and
a slowly changing curvature (radii down to ``min_radius``), starting 1-4 m from the AUV in
its front half-plane (``start_bearing_spread_deg``) with a heading within 90 deg of the AUV's.

``batch_size = [num_envs]``.  Keys (float32 unless said):

===================  ==========  ================================================================
key                  shape       meaning
===================  ==========  ================================================================
``"observation"``    ``[B, 7]``  :func:`waypoint_observation`, in the AUV's heading frame
``"action"``         ``[B, 2]``  ``[v, omega]`` command in ``[0, v_max] x [-omega_max, omega_max]``
``"reward"``         ``[B, 1]``  ``-w_distance * |p_g - p| - w_velocity * mean((v_g - v)^2)``
``"position"``       ``[B, 2]``  AUV world position (m)
``"heading"``        ``[B, 1]``  AUV world yaw psi (rad, [-pi, pi))
``"velocity"``       ``[B, 3]``  AUV body velocity ``[u, v, r]``
``"goal_position"``  ``[B, 2]``  goal world position (m)
``"goal_velocity"``  ``[B, 2]``  goal world velocity (m/s)
``"time"``           ``[B, 1]``  seconds since the reset
``"done"`` etc.      ``[B, 1]``  truncated after ``max_steps``; terminated when the goal is
                                 farther than ``terminate_distance`` (0 disables it)
===================  ==========  ================================================================

All state is in tensors; partial resets use the ``"_reset"`` mask with ``torch.where``.
Random numbers come from the env's own ``torch.Generator`` (:meth:`set_seed`), a fixed number
of draws per step, so a seed fixes every path whatever the actions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from ..config import EnvConfig
from ..sim.controller import ControllerGains
from ..sim.dynamics import FossenParams, wrap_angle
from ..sim.vehicle import VehicleModel, advance_vehicles
from ..utils.validation import check_int

__all__ = ["WaypointConfig", "WaypointEnv", "waypoint_observation", "waypoint_reward", "OBS_DIM"]

#: Size of :func:`waypoint_observation`'s last dimension.
OBS_DIM = 7


@dataclass
class WaypointConfig:
    """The goal's motion, the start states and the reward of :class:`WaypointEnv`."""

    max_steps: int = 400  # truncation (32 s at dt = 0.08)
    terminate_distance: float = 30.0  # goal farther than this (m) -> terminated; 0 disables
    w_distance: float = 1.0  # reward weight on the AUV-goal distance (m)
    w_velocity: float = 1.0  # reward weight on the velocity MSE (mean over x, y of (m/s)^2)
    # start: goal start_distance_min..max from the AUV, at a bearing within +- the spread of its
    # bow (180 = anywhere; a goal behind a slow AUV means a U-turn, a planning problem)
    start_distance_min: float = 1.0
    start_distance_max: float = 4.0
    start_bearing_spread_deg: float = 90.0
    start_heading_spread_deg: float = 90.0  # goal heading = AUV heading +- this (uniform)
    start_speed_max: float = 2.0  # initial goal speed ~ U(0, this); AUV surge ~ U(0, 1) * it
    # goal motion
    goal_speed_max: float = 2.0  # m/s
    goal_accel: float = 0.3  # m/s^2, limit on the speed's change
    speed_interval: float = 6.0  # s, mean time between new speed set-points
    stop_probability: float = 0.15  # chance that a new speed set-point is a stop
    min_radius: float = 12.0  # m, the tightest turn (|curvature| <= 1 / min_radius)
    curvature_rate: float = 0.02  # 1/(m s), limit on the curvature's change
    turn_interval: float = 5.0  # s, mean time between new curvature set-points
    straight_probability: float = 0.3  # chance that a new curvature set-point is 0

    def __post_init__(self) -> None:
        check_int("max_steps", self.max_steps, 1)
        for name in (
            "terminate_distance",
            "w_distance",
            "w_velocity",
            "start_distance_min",
            "start_bearing_spread_deg",
            "start_heading_spread_deg",
            "start_speed_max",
            "goal_speed_max",
            "goal_accel",
            "curvature_rate",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.start_distance_max < self.start_distance_min:
            raise ValueError("start_distance_max must be >= start_distance_min")
        for name in ("speed_interval", "turn_interval", "min_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("stop_probability", "straight_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


def _to_heading_frame(vec: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """World ``[..., 2]`` vectors in the frame rotated by psi (``c, s = cos, sin psi``)."""
    x, y = vec[..., 0], vec[..., 1]
    return torch.stack((c * x + s * y, -s * x + c * y), dim=-1)


def waypoint_observation(
    auv_eta: torch.Tensor, auv_nu: torch.Tensor, goal_pos: torch.Tensor, goal_vel: torch.Tensor
) -> torch.Tensor:
    """The point-reaching policy's observation, batched over any leading dims ``...``.

    Args:
        auv_eta: ``[..., 3]`` AUV world pose ``[x, y, psi]`` (m, m, rad).
        auv_nu: ``[..., 3]`` AUV body velocity ``[u, v, r]`` (m/s, m/s, rad/s).
        goal_pos: ``[..., 2]`` goal world position (m).
        goal_vel: ``[..., 2]`` goal world velocity (m/s).

    Returns:
        ``[..., 7]``: the goal's position relative to the AUV (2), the goal's velocity minus
        the AUV's world velocity (2), both in the AUV's heading frame (x forward, y to port),
        then ``[u, v, r]`` (3).  Physical units; the policy network scales them itself.
    """
    psi = auv_eta[..., 2]
    c, s = torch.cos(psi), torch.sin(psi)
    rel = _to_heading_frame(goal_pos - auv_eta[..., :2], c, s)
    rel_vel = _to_heading_frame(goal_vel, c, s) - auv_nu[..., :2]
    return torch.cat((rel, rel_vel, auv_nu), dim=-1)


def waypoint_reward(
    auv_eta: torch.Tensor,
    auv_nu: torch.Tensor,
    goal_pos: torch.Tensor,
    goal_vel: torch.Tensor,
    w_distance: float = 1.0,
    w_velocity: float = 1.0,
) -> torch.Tensor:
    """``[...]`` reward ``-w_distance * |p_g - p| - w_velocity * mean_xy((v_g - v_world)^2)``."""
    dist = torch.linalg.vector_norm(goal_pos - auv_eta[..., :2], dim=-1)
    psi = auv_eta[..., 2]
    c, s = torch.cos(psi), torch.sin(psi)
    u, v = auv_nu[..., 0], auv_nu[..., 1]
    world_vel = torch.stack((c * u - s * v, s * u + c * v), dim=-1)
    mse = (goal_vel - world_vel).square().mean(-1)
    return -w_distance * dist - w_velocity * mse


class WaypointEnv(EnvBase):
    """One AUV follows a goal point moving on a random smooth path (see the module docstring)."""

    batch_locked = True
    #: what checkpoints of a policy trained here record as its task (a
    #: TrackingEnv's is its scenario)
    task_name = "waypoint"
    n_agents = 1
    obs_dim = OBS_DIM

    def __init__(
        self,
        num_envs: int = 1,
        cfg: WaypointConfig | None = None,
        env_cfg: EnvConfig | None = None,
        dynamics: FossenParams | None = None,
        seed: int | None = 0,
        device="cpu",
    ):
        check_int("num_envs", num_envs, 1)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.cfg = cfg or WaypointConfig()
        self.env_cfg = env_cfg or EnvConfig()
        ec = self.env_cfg
        if not ec.dt > 0 or not (isinstance(ec.substeps, int) and ec.substeps >= 1):
            raise ValueError(
                f"env.dt must be > 0 and env.substeps an integer >= 1, got {ec.dt}, {ec.substeps}"
            )
        if not (ec.v_max > 0 and ec.omega_max > 0):
            raise ValueError(
                f"env.v_max and env.omega_max must be > 0, got {ec.v_max}, {ec.omega_max}"
            )
        self.num_envs = num_envs
        self.dt = float(ec.dt)
        self.substeps = int(ec.substeps)
        self.max_steps = int(self.cfg.max_steps)
        self.params = dynamics or FossenParams()
        self.gains = ControllerGains(ec.k_u, ec.k_r, ec.max_surge_force, ec.max_yaw_moment)
        self.model = VehicleModel.build(self.params, self.gains, self.device)
        self._act_low = torch.tensor([0.0, -ec.omega_max], device=self.device)
        self._act_high = torch.tensor([ec.v_max, ec.omega_max], device=self.device)
        self._make_specs()
        self._alloc_state()
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, dev = self.num_envs, self.device
        u = lambda *shape: Unbounded(shape=(b, *shape), device=dev)  # noqa: E731
        self.observation_spec = Composite(
            observation=u(OBS_DIM),
            position=u(2),
            heading=u(1),
            velocity=u(3),
            goal_position=u(2),
            goal_velocity=u(2),
            time=u(1),
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            action=Bounded(
                low=self._act_low.expand(b, 2),
                high=self._act_high.expand(b, 2),
                shape=(b, 2),
                device=dev,
            ),
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(reward=u(1), shape=(b,), device=dev)
        flag = lambda: Unbounded(shape=(b, 1), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(
            done=flag(), terminated=flag(), truncated=flag(), shape=(b,), device=dev
        )

    def _alloc_state(self) -> None:
        b, dev = self.num_envs, self.device
        z = lambda *shape: torch.zeros(b, *shape, device=dev)  # noqa: E731
        self._eta, self._nu = z(3), z(3)
        self._goal = z(2)  # goal position
        self._g_heading, self._g_speed, self._g_curv = z(), z(), z()
        self._g_speed_set, self._g_curv_set = z(), z()
        self._steps = z()

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device=self.device)
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))

    @property
    def action_low(self) -> torch.Tensor:
        """``[2]``: the smallest command ``[v, omega]``."""
        return self._act_low

    @property
    def action_high(self) -> torch.Tensor:
        """``[2]``: the largest command ``[v, omega]``."""
        return self._act_high

    _STATE = (
        "_eta",
        "_nu",
        "_goal",
        "_g_heading",
        "_g_speed",
        "_g_curv",
        "_g_speed_set",
        "_g_curv_set",
        "_steps",
    )

    def rng_states(self) -> dict[str, torch.Tensor]:
        """The env's random stream (what a checkpoint saves to resume exactly)."""
        return {"env": self.rng.get_state()}

    def set_rng_states(self, states) -> None:
        if "env" in states:
            self.rng.set_state(states["env"])

    def simulation_state(self) -> dict:
        """Every env's AUV and goal (episodes in flight included) and the random stream."""
        return {**{k: getattr(self, k).clone() for k in self._STATE}, **self.rng_states()}

    def load_simulation_state(self, state) -> None:
        for k in self._STATE:
            v = state[k]
            if v.shape != getattr(self, k).shape:
                raise ValueError(
                    f"env state {k} has shape {list(v.shape)}, this env's is "
                    f"{list(getattr(self, k).shape)} (another num_envs)"
                )
            setattr(self, k, v.to(self.device).clone())
        self.set_rng_states(state)

    def _rand(self, *shape) -> torch.Tensor:
        return torch.rand((self.num_envs, *shape), generator=self.rng, device=self.device)

    # ------------------------------------------------------------------ state
    def goal_velocity(self) -> torch.Tensor:
        """``[B, 2]`` world velocity of the goal."""
        h = self._g_heading
        return self._g_speed.unsqueeze(-1) * torch.stack((torch.cos(h), torch.sin(h)), dim=-1)

    def _start_state(self):
        """Fresh start states for every env (8 uniforms each, always drawn)."""
        cfg = self.cfg
        u = self._rand(8)
        psi = math.pi * (2.0 * u[:, 0] - 1.0)
        bearing = psi + math.radians(cfg.start_bearing_spread_deg) * (2.0 * u[:, 1] - 1.0)
        dist = cfg.start_distance_min + (cfg.start_distance_max - cfg.start_distance_min) * u[:, 2]
        goal = dist.unsqueeze(-1) * torch.stack((torch.cos(bearing), torch.sin(bearing)), dim=-1)
        g_heading = wrap_angle(
            psi + math.radians(cfg.start_heading_spread_deg) * (2.0 * u[:, 3] - 1.0)
        )
        g_speed = cfg.start_speed_max * u[:, 4]
        eta = torch.stack((torch.zeros_like(psi), torch.zeros_like(psi), psi), dim=-1)
        nu = torch.stack((g_speed * u[:, 5], torch.zeros_like(psi), torch.zeros_like(psi)), dim=-1)
        kmax = 1.0 / cfg.min_radius
        curv_set = torch.where(
            u[:, 6] < cfg.straight_probability, 0.0, kmax * (2.0 * u[:, 7] - 1.0)
        )
        return eta, nu, goal, g_heading, g_speed, curv_set

    def _advance_goal(self) -> None:
        """One control step of the goal: new set-points now and then, rate-limited tracking."""
        cfg, dt = self.cfg, self.dt
        u = self._rand(6)
        new_speed = torch.where(u[:, 1] < cfg.stop_probability, 0.0, cfg.goal_speed_max * u[:, 2])
        self._g_speed_set = torch.where(
            u[:, 0] < dt / cfg.speed_interval, new_speed, self._g_speed_set
        )
        kmax = 1.0 / cfg.min_radius
        new_curv = torch.where(
            u[:, 4] < cfg.straight_probability, 0.0, kmax * (2.0 * u[:, 5] - 1.0)
        )
        self._g_curv_set = torch.where(u[:, 3] < dt / cfg.turn_interval, new_curv, self._g_curv_set)
        da = cfg.goal_accel * dt
        speed = self._g_speed + (self._g_speed_set - self._g_speed).clamp(-da, da)
        dk = cfg.curvature_rate * dt
        self._g_curv = self._g_curv + (self._g_curv_set - self._g_curv).clamp(-dk, dk)
        mean_speed = 0.5 * (speed + self._g_speed)
        dh = mean_speed * self._g_curv * dt
        mid = self._g_heading + 0.5 * dh
        self._goal = self._goal + (mean_speed * dt).unsqueeze(-1) * torch.stack(
            (torch.cos(mid), torch.sin(mid)), -1
        )
        self._g_heading = wrap_angle(self._g_heading + dh)
        self._g_speed = speed

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.num_envs
        mask = None if tensordict is None else tensordict.get("_reset", None)
        eta, nu, goal, g_heading, g_speed, curv_set = self._start_state()
        zero = torch.zeros(b, device=self.device)
        if mask is None:
            self._eta, self._nu, self._goal = eta, nu, goal
            self._g_heading, self._g_speed, self._g_speed_set = g_heading, g_speed, g_speed
            self._g_curv, self._g_curv_set = curv_set, curv_set
            self._steps = zero
        else:
            m = mask.reshape(b)
            m2 = m.unsqueeze(-1)
            self._eta = torch.where(m2, eta, self._eta)
            self._nu = torch.where(m2, nu, self._nu)
            self._goal = torch.where(m2, goal, self._goal)
            self._g_heading = torch.where(m, g_heading, self._g_heading)
            self._g_speed = torch.where(m, g_speed, self._g_speed)
            self._g_speed_set = torch.where(m, g_speed, self._g_speed_set)
            self._g_curv = torch.where(m, curv_set, self._g_curv)
            self._g_curv_set = torch.where(m, curv_set, self._g_curv_set)
            self._steps = torch.where(m, zero, self._steps)
        flags = torch.zeros(b, 1, dtype=torch.bool, device=self.device)
        return self._pack(None, flags, flags, flags)

    def _pack(self, reward, done, terminated, truncated) -> TensorDict:
        b, dev = self.num_envs, self.device
        goal_vel = self.goal_velocity()
        src = {
            "observation": waypoint_observation(self._eta, self._nu, self._goal, goal_vel),
            "position": self._eta[:, :2],
            "heading": self._eta[:, 2:],
            "velocity": self._nu,
            "goal_position": self._goal,
            "goal_velocity": goal_vel,
            "time": (self._steps * self.dt).unsqueeze(-1),
            "done": done,
            "terminated": terminated,
            "truncated": truncated,
        }
        if reward is not None:
            src["reward"] = reward.unsqueeze(-1)
        return TensorDict._new_unsafe(source=src, batch_size=(b,), device=dev)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.shape != (self.num_envs, 2):
            raise ValueError(
                f"'action' must have shape {[self.num_envs, 2]}, got {list(action.shape)}"
            )
        if not bool(torch.isfinite(action).all()):
            raise ValueError("non-finite action")
        action = torch.maximum(
            torch.minimum(action.to(self._eta.dtype), self._act_high), self._act_low
        )
        self._eta, self._nu = advance_vehicles(
            self._eta, self._nu, action, self.model, self.dt, self.substeps
        )
        self._advance_goal()
        self._steps = self._steps + 1.0
        cfg = self.cfg
        goal_vel = self.goal_velocity()
        reward = waypoint_reward(
            self._eta, self._nu, self._goal, goal_vel, cfg.w_distance, cfg.w_velocity
        )
        truncated = (self._steps >= self.max_steps).unsqueeze(-1)
        if cfg.terminate_distance > 0:
            dist = torch.linalg.vector_norm(self._goal - self._eta[:, :2], dim=-1)
            terminated = (dist > cfg.terminate_distance).unsqueeze(-1)
        else:
            terminated = torch.zeros_like(truncated)
        return self._pack(reward, terminated | truncated, terminated, truncated)
