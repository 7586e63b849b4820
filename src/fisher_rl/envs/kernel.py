"""The pure tensor maths of one environment step, apart from TorchRL's plumbing.

:class:`TrackingKernel` holds every constant of a task (vehicle model, sonar ranges, reward
weights, scenario tables) and maps state tensors to the next state, the observation, the
reward and the done flags.  It has no Python branches on data, so ``torch.compile`` can fuse
it (``EnvConfig.compile``); the eager version is what the tests check.
"""

from __future__ import annotations

import torch

from ..config import RewardConfig
from ..sim.scenario import CompiledPath
from ..sim.sonar import SonarParams
from ..sim.vehicle import VehicleModel, advance_vehicles
from .geometry import world_geometry
from .observation import build_observation
from .rewards import tracking_reward

__all__ = ["TrackingKernel"]


class TrackingKernel:
    def __init__(
        self,
        *,
        model: VehicleModel,
        path: CompiledPath,
        obstacles: torch.Tensor,
        others: torch.Tensor,
        sonar: SonarParams,
        reward: RewardConfig,
        detection_radius: float,
        comm_range: float,
        dt: float,
        substeps: int,
        act_low: torch.Tensor,
        act_high: torch.Tensor,
        n_obstacles_observed: int,
        mask_undetected_target: bool,
        collision_distance: float,
        lost_target_timeout: float,
        max_steps: int,
        compile: bool = False,
    ):
        self.model, self.path, self.obstacles, self.others = model, path, obstacles, others
        self.sonar, self.reward_cfg = sonar, reward
        self.detection_radius, self.comm_range = detection_radius, comm_range
        self.dt, self.substeps = dt, substeps
        self.act_low, self.act_high = act_low, act_high
        self.n_obstacles_observed = n_obstacles_observed
        self.mask_undetected_target = mask_undetected_target
        self.collision_distance, self.lost_target_timeout = collision_distance, lost_target_timeout
        self.max_steps = max_steps
        if compile:
            self.step = torch.compile(self.step, dynamic=False)
            self.observe = torch.compile(self.observe, dynamic=False)

    def target(self, s: torch.Tensor, speed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Target position ``[B, 2]`` and world velocity ``[B, 2]`` at arclength ``s``."""
        pos, h = self.path.pose_at(s)
        return pos, speed.unsqueeze(-1) * torch.stack((torch.cos(h), torch.sin(h)), -1)

    def observe(self, eta, nu, s, speed, noise=None):
        """Observation ``[B, N, obs]``, the shared geometry, target position and velocity."""
        tgt, tgt_vel = self.target(s, speed)
        psi = eta[..., 2]
        c, sn = torch.cos(psi), torch.sin(psi)
        u, v = nu[..., 0], nu[..., 1]
        auv_vel = torch.stack((c * u - sn * v, sn * u + c * v), dim=-1)
        geo = world_geometry(eta[..., :2], tgt, self.obstacles, self.others)
        obs = build_observation(
            geo,
            psi,
            auv_vel,
            tgt_vel,
            self.others,
            sonar=self.sonar,
            detection_radius=self.detection_radius,
            comm_range=self.comm_range,
            n_obstacles_observed=self.n_obstacles_observed,
            mask_undetected_target=self.mask_undetected_target,
            noise=noise,
            heading_cos_sin=(c, sn),
            obstacle_radius=self.obstacles[:, 2],
        )
        return obs, geo, tgt, tgt_vel

    def step(self, eta, nu, s, speed, lost, steps, action, noise=None):
        """One control step from a finite action ``[B, N, 2]`` (clipped to the bounds here).

        Returns ``(eta, nu, s, lost, steps, obs, reward [B, N], target, target_vel,
        terminated [B], truncated [B])``; ``steps`` and ``lost`` (seconds without any AUV
        detecting the target) are float tensors.
        """
        action = torch.maximum(torch.minimum(action, self.act_high), self.act_low)
        eta, nu = advance_vehicles(eta, nu, action, self.model, self.dt, self.substeps)
        s = s + speed * self.dt
        steps = steps + 1.0
        obs, geo, tgt, tgt_vel = self.observe(eta, nu, s, speed, noise)
        reward = tracking_reward(geo.d_target, geo.d_others, geo.d_obstacle, self.reward_cfg)
        collided = (geo.d_obstacle < 0).flatten(1).any(-1) | (
            geo.d_others < self.collision_distance
        ).flatten(1).any(-1)
        seen = (geo.d_target <= self.detection_radius).any(-1)
        lost = torch.where(seen, torch.zeros_like(lost), lost + self.dt)
        terminated = collided | (lost >= self.lost_target_timeout)
        truncated = ((s >= self.path.length) | (steps >= self.max_steps)) & ~terminated
        return eta, nu, s, lost, steps, obs, reward, tgt, tgt_vel, terminated, truncated
