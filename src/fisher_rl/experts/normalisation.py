"""Expert-normalised returns: the constants (expert and uniform-random mean returns in every
reward setting) are measured once and stored with the expert dataset, and :class:`ReturnNormaliser`
is the one function every part of the platform normalises a return with."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import torch

from ..envs.rewards import REWARD_SETTINGS, reward_of_positions

__all__ = ["episode_returns", "normalisation_constants", "ReturnNormaliser"]


def episode_returns(td, obstacles, reward_cfg, setting: str) -> torch.Tensor:
    """Per-episode return (mean over AUVs) of TED transitions, in reward ``setting``."""
    cfg = replace(reward_cfg, setting=setting)
    r = reward_of_positions(
        td.get(("next", "agents", "position")),
        td.get(("next", "target", "position")),
        obstacles,
        cfg,
    ).mean(-1)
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


@dataclass(frozen=True)
class ReturnNormaliser:
    """``(ret - random) / (expert - random)``: a return as the share of the way from the
    uniform-random policy's mean return to the expert's (1: the expert's, 0: random), for
    floats and tensors alike."""

    expert: float
    random: float

    def __call__(self, ret):
        return (ret - self.random) / (self.expert - self.random)

    @classmethod
    def of(cls, constants: Mapping | None, setting: str) -> ReturnNormaliser | None:
        """The normaliser of ``setting`` from an expert file's constants (its metadata's
        ``normalisation``), or None when the file holds none for it."""
        c = (constants or {}).get(str(setting))
        return None if c is None else cls(expert=float(c["expert"]), random=float(c["random"]))
