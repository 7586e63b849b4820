"""Artificial potential field (Khatib 1986) for tracking a moving target in formation.

Each AUV is attracted to its *tracking slot*, a point ``slot_distance`` (d_min^t = 12 m)
from the target, the slots spread behind the target with ``spacing`` (d_min^l = 16 m)
between neighbours; it is repelled from obstacles whose edge is closer than
``obstacle_influence`` and from AUVs closer than ``spacing``.  The field gives a desired
world velocity; everything is batched over ``[B, N]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..sim.dynamics import wrap_angle

__all__ = ["APFConfig", "slot_angles", "tracking_slots", "apf_velocity", "velocity_to_command"]


@dataclass
class APFConfig:
    slot_distance: float = 12.0  # d_min^t
    spacing: float = 16.0  # d_min^l
    k_attract: float = 0.8  # 1/s, gain on the slot error
    obstacle_influence: float = 12.0  # edge distance (m) below which obstacles repel
    slot_clearance: float = 9.5  # slots closer than this to an obstacle edge are pushed out
    k_obstacle: float = 3.0  # m/s of push at the obstacle edge
    k_agent: float = 1.0  # m/s of push between AUVs, linear below `spacing`
    agent_close: float = 8.0  # below this AUV distance a steep 1/d repulsion adds in
    k_agent_close: float = 8.0  # m of that repulsion (push = k (1/d - 1/close))
    v_max: float = 2.4
    k_heading: float = 2.0  # 1/s, heading-error gain when turning a velocity into [v, omega]
    omega_max: float = 1.0


def slot_angles(n_agents: int, cfg: APFConfig, device=None) -> torch.Tensor:
    """``[N]`` slot bearings relative to the target's heading (pi = straight behind)."""
    step = 2.0 * math.asin(min(1.0, cfg.spacing / (2.0 * cfg.slot_distance)))
    idx = torch.arange(n_agents, dtype=torch.float32, device=device) - (n_agents - 1) / 2.0
    return math.pi + step * idx  # agent 0 on the +y side, like the start offsets


def tracking_slots(target_pos, target_vel, n_agents: int, cfg: APFConfig, obstacles=None) -> torch.Tensor:
    """``[B, N, 2]`` slot positions around the target (``[B, 2]`` position and velocity).

    With ``obstacles`` ``[M, 3]``, a slot closer than ``slot_clearance`` to an obstacle's edge
    is moved radially out to that clearance, so the attraction never pulls into danger.
    """
    h = torch.atan2(target_vel[..., 1], target_vel[..., 0]).unsqueeze(-1)
    ang = h + slot_angles(n_agents, cfg, target_pos.device)
    slots = target_pos.unsqueeze(-2) + cfg.slot_distance * torch.stack((torch.cos(ang), torch.sin(ang)), -1)
    if obstacles is not None and obstacles.numel():
        rel = slots.unsqueeze(-2) - obstacles[:, :2]  # [B, N, M, 2]
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True).clamp_min(1e-6)
        safe = obstacles[:, 2:3].T.unsqueeze(-1) + cfg.slot_clearance
        out = (safe - dist).clamp_min(0.0)
        slots = slots + (out * rel / dist).sum(-2)
    return slots


def apf_velocity(pos, target_pos, target_vel, obstacles, cfg: APFConfig, slots=None) -> torch.Tensor:
    """Desired world velocity ``[B, N, 2]`` of AUVs at ``pos`` ``[B, N, 2]``.

    Feed-forward of the target's velocity + attraction to the slot + repulsions, with the
    total clipped to ``v_max``.
    """
    n = pos.shape[-2]
    if slots is None:
        slots = tracking_slots(target_pos, target_vel, n, cfg, obstacles)
    v = target_vel.unsqueeze(-2) + cfg.k_attract * (slots - pos)
    if obstacles.numel():
        rel = pos.unsqueeze(-2) - obstacles[:, :2]  # [B, N, M, 2] away from the centre
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True).clamp_min(1e-6)
        edge = dist - obstacles[:, 2:3].T.unsqueeze(-1)
        push = ((cfg.obstacle_influence - edge) / cfg.obstacle_influence).clamp(0.0, None)
        v = v + cfg.k_obstacle * (push * rel / dist).sum(-2)
    rel = pos.unsqueeze(-2) - pos.unsqueeze(-3)  # [B, N, N, 2]: i - j
    dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
    d = dist.clamp_min(0.5)
    push = cfg.k_agent * ((cfg.spacing - d) / cfg.spacing).clamp(0.0, 1.0)
    push = push + cfg.k_agent_close * (1.0 / d - 1.0 / cfg.agent_close).clamp_min(0.0)
    push = push * (dist > 1e-6)  # no self-repulsion
    v = v + (push * rel / d).sum(-2)
    speed = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v * (cfg.v_max / speed.clamp_min(cfg.v_max))


def velocity_to_command(v_des, heading, cfg: APFConfig) -> torch.Tensor:
    """Turn a desired world velocity into FISHER's action ``[v, omega]`` ``[B, N, 2]``.

    Turn towards the velocity's direction, and slow down while badly misaligned.
    """
    err = wrap_angle(torch.atan2(v_des[..., 1], v_des[..., 0]) - heading)
    speed = torch.linalg.vector_norm(v_des, dim=-1) * torch.cos(err).clamp_min(0.0)
    omega = (cfg.k_heading * err).clamp(-cfg.omega_max, cfg.omega_max)
    return torch.stack((speed.clamp(0.0, cfg.v_max), omega), dim=-1)


class ParticlePlanner:
    """The sim2sim planning world: one massless particle per AUV, moved by the APF field.

    No hydrodynamics: ``x <- x + dt * v_apf(x)``, with the speed capped at ``cfg.v_max``.
    The particles' positions and velocities are the points that the real AUVs then reach
    with the learned point-reaching policy.  Batched over ``[B, N]``; ``reset_where`` starts
    the particles of the masked envs at the AUVs' own positions.
    """

    def __init__(self, obstacles: torch.Tensor, cfg: APFConfig):
        self.obstacles, self.cfg = obstacles, cfg
        self.pos: torch.Tensor | None = None

    def reset_where(self, mask: torch.Tensor, auv_pos: torch.Tensor) -> None:
        """``mask`` ``[B]`` bool: which envs start a new episode (all on first use)."""
        if self.pos is None or self.pos.shape != auv_pos.shape:
            self.pos = auv_pos.clone()
        else:
            self.pos = torch.where(mask.view(-1, 1, 1), auv_pos, self.pos)

    def advance(self, target_pos, target_vel, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Move every particle one step; returns their new positions and velocities."""
        v = apf_velocity(self.pos, target_pos, target_vel, self.obstacles, self.cfg)
        self.pos = self.pos + dt * v
        return self.pos, v
