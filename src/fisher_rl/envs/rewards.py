"""The tracking reward of eq. 12-15 (Table 1 constants), for the three reward settings.

    r_ti = max(d_i - d_min^t, 0)                                      (12)
    r_o  = sum_j max(d_safe - d_ij, 0) + sum_k max(d_safe - d_ik, 0)    (13)
    r_l  = max(min_j d_ij - d_min^l, 0)                                (14)
    r_i  = a (w1 r_tc + w2 r_ti) + w3 r_o + w4 r_l + r_b               (15)

``d_ik`` is measured to the obstacle's edge.  ``r_tc`` aggregates ``r_ti`` over the team
(``min`` by default, see :class:`~fisher_rl.config.RewardConfig`).  This reward is the
indicator that learning curves are drawn with; FISHER itself never trains on it.
"""

from __future__ import annotations

import torch

from ..config import RewardConfig
from .geometry import world_geometry

__all__ = ["REWARD_SETTINGS", "reward_weights", "tracking_reward", "reward_terms"]

#: (w1, w2) of each setting: w1 weighs the team term r_tc, w2 the per-AUV term r_ti.
REWARD_SETTINGS = {"cooperative": (1.0, 0.0), "mixed": (0.5, 0.5), "split": (0.0, 1.0)}


def reward_weights(setting: str) -> tuple[float, float]:
    try:
        return REWARD_SETTINGS[setting]
    except KeyError:
        raise ValueError(
            f"unknown reward setting {setting!r}; expected one of {', '.join(REWARD_SETTINGS)}"
        ) from None


def reward_terms(d_target, d_auv, d_obstacle, cfg: RewardConfig) -> dict[str, torch.Tensor]:
    """The terms of eq. 12-14, each ``[B, N]``.

    ``d_auv`` holds each AUV's distances to the others, ``[B, N, N-1]`` (or ``[B, N, N]``
    with +inf on the diagonal); ``d_obstacle`` ``[B, N, M]`` is measured to obstacle edges.
    """
    r_ti = (d_target - cfg.d_min_target).clamp_min(0.0)
    r_o = (cfg.d_safe - d_auv).clamp_min(0.0).sum(-1) + (cfg.d_safe - d_obstacle).clamp_min(
        0.0
    ).sum(-1)
    r_l = (d_auv.amin(-1) - cfg.d_min_swarm).clamp_min(0.0)
    if cfg.team_aggregate == "min":
        r_tc = r_ti.amin(-1, keepdim=True).expand_as(r_ti)
    elif cfg.team_aggregate == "max":
        r_tc = r_ti.amax(-1, keepdim=True).expand_as(r_ti)
    else:
        raise ValueError(
            f"unknown reward team_aggregate {cfg.team_aggregate!r}; expected 'min' or 'max'"
        )
    return {"r_ti": r_ti, "r_tc": r_tc, "r_o": r_o, "r_l": r_l}


def tracking_reward(d_target, d_auv, d_obstacle, cfg: RewardConfig) -> torch.Tensor:
    """Eq. 15, ``[B, N]``."""
    w1, w2 = reward_weights(cfg.setting)
    t = reward_terms(d_target, d_auv, d_obstacle, cfg)
    return (
        cfg.a * (w1 * t["r_tc"] + w2 * t["r_ti"]) + cfg.w3 * t["r_o"] + cfg.w4 * t["r_l"] + cfg.r_b
    )


def reward_of_positions(auv_pos, target_pos, obstacles, cfg: RewardConfig) -> torch.Tensor:
    """Eq. 15 recomputed from world positions (``[..., N, 2]`` and ``[..., 2]``), e.g. to score
    a recorded dataset in another reward setting.  Returns ``[..., N]``."""
    lead = auv_pos.shape[:-2]
    n = auv_pos.shape[-2]
    geo = world_geometry(auv_pos.reshape(-1, n, 2), target_pos.reshape(-1, 2), obstacles)
    return tracking_reward(geo.d_target, geo.d_others, geo.d_obstacle, cfg).reshape(*lead, n)
