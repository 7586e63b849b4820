"""Pairwise geometry of one world state, computed once per step and shared by the
observation, the reward, the termination test and the metrics."""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["Geometry", "world_geometry", "others_index", "norm2"]


def norm2(v: torch.Tensor) -> torch.Tensor:
    """Length of 2-D vectors ``[..., 2]`` (``hypot`` is ~3x faster than ``vector_norm`` here)."""
    return torch.hypot(v[..., 0], v[..., 1])


class Geometry(NamedTuple):
    rel_target: torch.Tensor  # [B, N, 2] target - AUV i (world frame)
    rel_others: torch.Tensor  # [B, N, N-1, 2] AUV j - AUV i for the others j of i (index order)
    rel_obstacle: torch.Tensor  # [B, N, M, 2] obstacle centre - AUV i
    d_target: torch.Tensor  # [B, N]
    d_others: torch.Tensor  # [B, N, N-1]
    d_obstacle: torch.Tensor  # [B, N, M] distance to the obstacle's edge (< 0 inside)


def others_index(n_agents: int, device=None) -> torch.Tensor:
    """``[N, N-1]``: for agent i, the other agents in index order (i skipped)."""
    idx = torch.arange(n_agents, device=device).expand(n_agents, n_agents)
    keep = ~torch.eye(n_agents, dtype=torch.bool, device=device)
    return idx[keep].view(n_agents, n_agents - 1)


def gather_others(x: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
    """``x`` ``[B, N, F]`` -> ``[B, N, N-1, F]``: row i holds the others of agent i."""
    b, n, f = x.shape
    return x.index_select(1, others.flatten()).view(b, n, n - 1, f)


def world_geometry(
    pos: torch.Tensor,
    target: torch.Tensor,
    obstacles: torch.Tensor,
    others: torch.Tensor | None = None,
) -> Geometry:
    """``pos`` ``[B, N, 2]``, ``target`` ``[B, 2]``, ``obstacles`` ``[M, 3]``."""
    if others is None:
        others = others_index(pos.shape[-2], pos.device)
    rel_target = target.unsqueeze(-2) - pos
    rel_others = gather_others(pos, others) - pos.unsqueeze(-2)
    rel_obstacle = obstacles[:, :2] - pos.unsqueeze(-2)
    return Geometry(
        rel_target,
        rel_others,
        rel_obstacle,
        norm2(rel_target),
        norm2(rel_others),
        norm2(rel_obstacle) - obstacles[:, 2],
    )
