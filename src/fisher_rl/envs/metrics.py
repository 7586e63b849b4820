"""The paper's six performance indicators (and the journal's algebraic connectivity),
batched over rollouts.

Inputs are world-state trajectories with time on dimension -3 for AUVs (``[..., T, N, 2]``)
and -2 for the target (``[..., T, 2]``), plus an optional ``valid`` mask ``[..., T]`` for
episodes that ended early.  Standard deviations are over time, population (``correction=0``).
"""

from __future__ import annotations

import math

import torch

from ..sim.sonar import SonarParams, passive_echo_margin

__all__ = ["INDICATORS", "tracking_indicators", "algebraic_connectivity", "closest_obstacle_edge"]

INDICATORS = (
    "min_distance_mean",
    "min_distance_std",
    "consistency_mean",
    "consistency_std",
    "min_obstacle_distance",
    "danger_time",
)


def _masked_mean_std(x: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    w = valid.to(x.dtype)
    cnt = w.sum(-1).clamp_min(1.0)
    mean = (x * w).sum(-1) / cnt
    var = (((x - mean.unsqueeze(-1)) ** 2) * w).sum(-1) / cnt
    return mean, var.sqrt()


def algebraic_connectivity(pos: torch.Tensor, sonar: SonarParams = SonarParams()) -> torch.Tensor:
    """Second-smallest Laplacian eigenvalue of the passive-sonar link graph, ``[...]`` from
    ``pos`` ``[..., N, 2]``: ``a_ij = SL - TL(d_ij) - NL + DI``, kept where ``a_ij >= DT``."""
    n = pos.shape[-2]
    d = torch.cdist(pos, pos)
    a = passive_echo_margin(d, sonar) + sonar.detection_threshold  # SL - TL - NL + DI
    eye = torch.eye(n, dtype=torch.bool, device=pos.device)
    a = torch.where((a >= sonar.detection_threshold) & ~eye, a, torch.zeros_like(a))
    lap = torch.diag_embed(a.sum(-1)) - a
    return torch.linalg.eigvalsh(lap)[..., 1]


def closest_obstacle_edge(auv_pos: torch.Tensor, obstacles: torch.Tensor) -> torch.Tensor:
    """``[...]``: the distance from the AUVs ``[..., N, 2]`` to the nearest obstacle edge
    (``obstacles`` ``[M, 3]``: x, y, radius), the smallest over AUVs and
    obstacles (+inf for none)."""
    if not obstacles.numel():
        return torch.full(auv_pos.shape[:-2], math.inf, dtype=auv_pos.dtype, device=auv_pos.device)
    edge = (
        torch.linalg.vector_norm(auv_pos.unsqueeze(-2) - obstacles[:, :2], dim=-1) - obstacles[:, 2]
    )
    return edge.flatten(-2).amin(-1)


def tracking_indicators(
    auv_pos: torch.Tensor,
    target_pos: torch.Tensor,
    obstacles: torch.Tensor,
    dt: float,
    valid: torch.Tensor | None = None,
    d_safe: float = 8.0,
    sonar: SonarParams = SonarParams(),
) -> dict[str, torch.Tensor]:
    """Indicators per episode (each ``[...]``).

    * min-distance: target to the nearest AUV, per step; mean and std over the episode.
    * consistency: distance between AUVs (mean over pairs for N > 2); mean and std.
    * min obstacle distance: smallest AUV-to-obstacle-edge distance over the episode
      (+inf without obstacles).
    * danger time: seconds with at least one AUV closer than ``d_safe`` to an obstacle edge.
    * algebraic connectivity: mean over the episode of the link graph's lambda_2.
    """
    n = auv_pos.shape[-2]
    if valid is None:
        valid = torch.ones(auv_pos.shape[:-2], dtype=torch.bool, device=auv_pos.device)
    d_t = torch.linalg.vector_norm(auv_pos - target_pos.unsqueeze(-2), dim=-1).amin(-1)
    iu = torch.triu_indices(n, n, 1, device=auv_pos.device)
    d_pair = torch.linalg.vector_norm(auv_pos[..., iu[0], :] - auv_pos[..., iu[1], :], dim=-1).mean(
        -1
    )
    md_mean, md_std = _masked_mean_std(d_t, valid)
    c_mean, c_std = _masked_mean_std(d_pair, valid)
    if obstacles.numel():
        closest = closest_obstacle_edge(auv_pos, obstacles)  # [..., T]
        inf = torch.full_like(closest, math.inf)
        min_obs = torch.where(valid, closest, inf).amin(-1)
        danger = ((closest < d_safe) & valid).sum(-1).to(auv_pos.dtype) * dt
    else:
        min_obs = torch.full(md_mean.shape, math.inf, dtype=auv_pos.dtype, device=auv_pos.device)
        danger = torch.zeros_like(md_mean)
    lam, _ = _masked_mean_std(algebraic_connectivity(auv_pos, sonar), valid)
    return {
        "min_distance_mean": md_mean,
        "min_distance_std": md_std,
        "consistency_mean": c_mean,
        "consistency_std": c_std,
        "min_obstacle_distance": min_obs,
        "danger_time": danger,
        "algebraic_connectivity": lam,
        "episode_length": valid.sum(-1).to(auv_pos.dtype) * dt,
    }
