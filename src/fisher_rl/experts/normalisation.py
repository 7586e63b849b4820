"""Expert-normalised returns: the constants (expert and uniform-random mean returns in every
reward setting) are measured once and stored with the expert dataset."""

from __future__ import annotations

from dataclasses import replace

import torch

from ..envs.rewards import REWARD_SETTINGS, reward_of_positions

__all__ = ["episode_returns", "normalisation_constants", "normalise"]


def episode_returns(td, obstacles, reward_cfg, setting: str) -> torch.Tensor:
    """Per-episode return (mean over AUVs) of TED transitions, in reward ``setting``."""
    cfg = replace(reward_cfg, setting=setting)
    r = reward_of_positions(td.get(("next", "agents", "position")), td.get(("next", "target", "position")),
                            obstacles, cfg).mean(-1)
    ep = td.get("episode")
    ids, inv = torch.unique(ep, return_inverse=True)
    return torch.zeros(len(ids), dtype=r.dtype).index_add_(0, inv, r)


def normalisation_constants(expert_td, random_td, obstacles, reward_cfg) -> dict:
    """``{setting: {"expert": mean return, "random": mean return}}`` for the three settings."""
    out = {}
    for s in REWARD_SETTINGS:
        out[s] = {
            "expert": float(episode_returns(expert_td, obstacles, reward_cfg, s).mean()),
            "random": float(episode_returns(random_td, obstacles, reward_cfg, s).mean()),
        }
    return out


def normalise(ret, constants: dict, setting: str):
    """(ret - random) / (expert - random) with the constants of ``setting``."""
    c = constants[setting]
    return (ret - c["random"]) / (c["expert"] - c["random"])
