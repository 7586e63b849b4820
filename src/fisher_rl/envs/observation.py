"""The per-AUV observation of eq. 10, in each AUV's own heading frame.

Layout of the last dimension (size ``4 + 4 (N - 1) + 2 N_o``):

* ``[0:2]`` target position relative to the AUV, ``[2:4]`` target velocity relative to the
  AUV's world velocity; zeros when the target is beyond the detection radius (optional);
* for each other AUV j (index order, i skipped): relative position (2) then relative
  velocity (2); zeros when j is beyond the communication range;
* for the ``N_o`` nearest detected obstacles: ``EM cos(theta), EM sin(theta)``, the active
  echo margin (dB) of the obstacle's nearest point times the unit bearing; zeros when fewer
  than ``N_o`` obstacles are detected (EM < 0).

Rotating every relative vector by the AUV's heading makes the observation invariant to
translating and rotating the whole world.
"""

from __future__ import annotations

import torch

from ..sim.sonar import SonarParams, active_echo_margin
from .geometry import Geometry, gather_others, norm2

__all__ = ["observation_size", "build_observation"]


def observation_size(n_agents: int, n_obstacles_observed: int) -> int:
    return 4 + 4 * (n_agents - 1) + 2 * n_obstacles_observed


def build_observation(
    geo: Geometry,
    heading: torch.Tensor,
    auv_vel: torch.Tensor,
    target_vel: torch.Tensor,
    others: torch.Tensor,
    *,
    sonar: SonarParams,
    detection_radius: float,
    comm_range: float,
    n_obstacles_observed: int,
    mask_undetected_target: bool = True,
    noise: torch.Tensor | None = None,
    heading_cos_sin: tuple[torch.Tensor, torch.Tensor] | None = None,
    obstacle_radius: torch.Tensor | None = None,
) -> torch.Tensor:
    """``[B, N, obs]`` from the shared geometry.

    ``heading`` ``[B, N]``, ``auv_vel`` ``[B, N, 2]`` (world), ``target_vel`` ``[B, 2]``,
    ``others`` the ``[N, N-1]`` index of :func:`~fisher_rl.envs.geometry.others_index`;
    ``noise`` (optional) ``[B, N, 2 N, 2]`` is added to the relative states, in the order
    (target position, target velocity, other positions..., other velocities...).
    ``heading_cos_sin`` and ``obstacle_radius`` ``[M]`` are optional, already-computed
    values that save transcendental functions on the hot path.
    """
    b, n = heading.shape
    m = geo.rel_obstacle.shape[-2]
    vel_others = gather_others(auv_vel, others) - auv_vel.unsqueeze(-2)
    vecs = torch.cat(
        (
            geo.rel_target.unsqueeze(-2),
            (target_vel.unsqueeze(-2) - auv_vel).unsqueeze(-2),
            geo.rel_others,
            vel_others,
            geo.rel_obstacle,
        ),
        dim=-2,
    )  # [B, N, 2 + 2 (N-1) + M, 2] world frame
    c, s = (
        heading_cos_sin if heading_cos_sin is not None else (torch.cos(heading), torch.sin(heading))
    )
    c, s = c.unsqueeze(-1), s.unsqueeze(-1)
    x, y = vecs[..., 0], vecs[..., 1]
    body = torch.stack((c * x + s * y, c * y - s * x), dim=-1)  # rotate by -heading
    rel = body[..., : 2 * n, :]
    if noise is not None:
        rel = rel + noise
    # visibility of each relative-state row: target rows by detection, others by comm range
    ones = torch.ones_like(geo.d_target).unsqueeze(-1)
    seen_t = (
        (geo.d_target <= detection_radius).unsqueeze(-1).to(rel.dtype)
        if mask_undetected_target
        else ones
    )
    in_range = (geo.d_others <= comm_range).to(rel.dtype)
    vis = torch.cat((seen_t, seen_t, in_range, in_range), dim=-1)  # [B, N, 2 N]
    rel = rel * vis.unsqueeze(-1)
    target_part = rel[..., :2, :].reshape(b, n, 4)
    # per other AUV: (dx, dy, dvx, dvy)
    others_part = torch.stack((rel[..., 2 : n + 1, :], rel[..., n + 1 :, :]), dim=-2).reshape(
        b, n, 4 * (n - 1)
    )
    obs_part = _obstacle_features(
        geo.d_obstacle,
        body[..., 2 * n :, :],
        sonar,
        detection_radius,
        n_obstacles_observed,
        m,
        obstacle_radius,
    )
    return torch.cat((target_part, others_part, obs_part), dim=-1)


def _obstacle_features(edge, body_rel, sonar, detection_radius, k, m, radius=None):
    """``[B, N, 2 k]``: EM-scaled bearings of the k nearest detected obstacles."""
    b, n = edge.shape[:2]
    if m == 0 or k == 0:
        return edge.new_zeros(b, n, 2 * k)
    # unit bearings; the distance to the centre is the edge distance + the radius when known
    centre = (edge + radius) if radius is not None else norm2(body_rel)
    body_rel = body_rel / centre.clamp_min(1e-6).unsqueeze(-1)
    kk = min(k, m)
    if m == 2:
        # the shipped scenarios: an elementwise swap that torch.compile fuses (topk does not)
        swap = edge[..., 1] < edge[..., 0]
        e0, e1 = edge[..., 0], edge[..., 1]
        b0, b1 = body_rel[..., 0, :], body_rel[..., 1, :]
        sw = swap.unsqueeze(-1)
        dist = torch.stack((torch.where(swap, e1, e0), torch.where(swap, e0, e1)), -1)[..., :kk]
        bearing = torch.stack((torch.where(sw, b1, b0), torch.where(sw, b0, b1)), -2)[..., :kk, :]
    elif m > 1:
        dist, idx = torch.topk(edge, kk, dim=-1, largest=False)  # nearest first
        bearing = torch.gather(body_rel, -2, idx.unsqueeze(-1).expand(b, n, kk, 2))
    else:
        dist, bearing = edge, body_rel
    em = active_echo_margin(dist.clamp_min(1.0), sonar)
    em = torch.where(dist <= detection_radius, em.clamp_min(0.0), torch.zeros_like(em))
    feats = (em.unsqueeze(-1) * bearing).reshape(b, n, 2 * kk)
    if kk < k:
        feats = torch.cat((feats, feats.new_zeros(b, n, 2 * (k - kk))), dim=-1)
    return feats
