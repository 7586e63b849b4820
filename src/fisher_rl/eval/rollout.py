"""Batched evaluation rollouts: one episode per env, cut at each env's first ``done``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from ..envs.metrics import tracking_indicators

__all__ = ["rollout_episodes", "episode_valid_mask", "indicators_of_rollout"]


def episode_valid_mask(done: torch.Tensor) -> torch.Tensor:
    """``[B, T]`` True up to and including each env's first done (``done`` ``[B, T, 1]``)."""
    d = done.squeeze(-1).to(torch.long)
    before = torch.cumsum(d, dim=-1) - d  # dones strictly before t
    return before == 0


@torch.no_grad()
def rollout_episodes(env, policy, max_steps: int | None = None) -> TensorDictBase:
    """Run ``policy`` from a fresh reset for one episode in every env and store the per-step
    ``"valid"`` mask ``[B, T]`` of each env's episode.

    TorchRL's ``env.rollout(break_when_all_done=True)`` stops stepping the envs that are
    done (``"_step"`` mask) and ends when all are, so ``T`` is the longest episode."""
    steps = max_steps or env.max_steps
    td = env.rollout(
        steps, policy, break_when_any_done=False, break_when_all_done=True, auto_reset=True
    )
    td.set("valid", episode_valid_mask(td.get(("next", "done"))))
    return td


def indicators_of_rollout(env, td: TensorDictBase) -> dict[str, torch.Tensor]:
    """Six indicators (+ lambda and mean reward) per env of a :func:`rollout_episodes` output."""
    valid = td.get("valid")
    ind = tracking_indicators(
        td.get(("next", "agents", "position")),
        td.get(("next", "target", "position")),
        env.scenario.obstacles,
        env.dt,
        valid=valid,
        d_safe=env.reward_cfg.d_safe,
        sonar=env.sonar,
    )
    rew = td.get(("next", "agents", "reward")).squeeze(-1)  # [B, T, N]
    ind["return"] = (rew * valid.unsqueeze(-1)).sum(1).mean(-1)
    term = (td.get(("next", "terminated")).squeeze(-1) & valid).any(-1)
    ind["terminated"] = term.to(rew.dtype)
    return ind


def rollout_to_transitions(td: TensorDictBase, first_episode: int = 0) -> TensorDictBase:
    """Flatten a :func:`rollout_episodes` output ``[B, T]`` into TED transitions ``[sum valid]``.

    Keeps each env's first episode, adds ``"episode"`` (``first_episode + env index``) and
    ``"step_count"`` ``[.., 1]``, and drops the bookkeeping keys.
    """
    valid = td.get("valid")
    b, t = valid.shape
    ep = (
        torch.arange(first_episode, first_episode + b, device=valid.device)
        .unsqueeze(1)
        .expand(b, t)
    )
    step = torch.arange(t, device=valid.device).unsqueeze(0).expand(b, t)
    out = td.exclude("valid", "_reset", ("next", "_reset"))
    out.set("episode", ep)
    out.set("step_count", step.unsqueeze(-1))
    return out[valid]
