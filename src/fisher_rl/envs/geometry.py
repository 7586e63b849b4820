"""Pairwise geometry of one world state, computed once per step and shared by the
observation, the reward, the termination test and the metrics."""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["Geometry", "world_geometry", "others_index"]


class Geometry(NamedTuple):
    rel_target: torch.Tensor  # [B, N, 2] target - AUV (world frame)
    rel_auv: torch.Tensor  # [B, N, N, 2] AUV j - AUV i
    rel_obstacle: torch.Tensor  # [B, N, M, 2] obstacle centre - AUV
    d_target: torch.Tensor  # [B, N]
    d_auv: torch.Tensor  # [B, N, N], +inf on the diagonal
    d_obstacle: torch.Tensor  # [B, N, M] distance to the obstacle's edge (< 0 inside)


def others_index(n_agents: int, device=None) -> torch.Tensor:
    """``[N, N-1]``: for agent i, the other agents in index order (i skipped)."""
    idx = torch.arange(n_agents, device=device).expand(n_agents, n_agents)
    keep = ~torch.eye(n_agents, dtype=torch.bool, device=device)
    return idx[keep].view(n_agents, n_agents - 1)


def world_geometry(pos: torch.Tensor, target: torch.Tensor, obstacles: torch.Tensor) -> Geometry:
    """``pos`` ``[..., N, 2]``, ``target`` ``[..., 2]``, ``obstacles`` ``[M, 3]``."""
    n = pos.shape[-2]
    rel_target = target.unsqueeze(-2) - pos
    rel_auv = pos.unsqueeze(-3) - pos.unsqueeze(-2)
    rel_obstacle = obstacles[:, :2] - pos.unsqueeze(-2)
    d_target = torch.linalg.vector_norm(rel_target, dim=-1)
    eye = torch.eye(n, dtype=torch.bool, device=pos.device)
    d_auv = torch.linalg.vector_norm(rel_auv, dim=-1).masked_fill(eye, float("inf"))
    d_obstacle = torch.linalg.vector_norm(rel_obstacle, dim=-1) - obstacles[:, 2]
    return Geometry(rel_target, rel_auv, rel_obstacle, d_target, d_auv, d_obstacle)
