"""Turning expert rollouts into a demonstration dataset, with the constants that
normalise returns (expert = 1, uniform random policy = 0)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from ..eval.rollout import indicators_of_rollout, rollout_episodes, rollout_to_transitions
from ..eval.tables import summarize
from .demos import ExpertPolicy

__all__ = ["UniformRandomPolicy", "expert_demonstrations", "random_transitions"]


class UniformRandomPolicy:
    """Uniform random actions within the env's bounds (the 0 of normalised returns)."""

    def __init__(self, env, seed: int = 0):
        self.spec = env.full_action_spec[("agents", "action")]
        self.gen = torch.Generator(device=env.device).manual_seed(seed)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        low, high = self.spec.space.low, self.spec.space.high
        u = torch.rand(low.shape, generator=self.gen, device=low.device)
        td.set(("agents", "action"), low + (high - low) * u)
        return td


@torch.no_grad()
def expert_demonstrations(env, policy: ExpertPolicy | None = None) -> tuple[TensorDictBase, dict]:
    """One expert episode per env of ``env`` (run as one batch).

    Returns the TED transitions and ``{indicator: (mean, std)}`` plus the per-episode
    returns (``"returns"``: mean over AUVs, ``"agent_returns"``: per AUV).
    """
    policy = policy or ExpertPolicy.for_env(env)
    td = rollout_episodes(env, policy)
    ind = indicators_of_rollout(env, td)
    valid = td.get("valid")
    # [B, N]
    agent_ret = (td.get(("next", "agents", "reward")).squeeze(-1) * valid.unsqueeze(-1)).sum(1)
    summary = summarize(ind)
    summary["returns"] = agent_ret.mean(-1).tolist()
    summary["agent_returns"] = agent_ret.tolist()
    return rollout_to_transitions(td), summary


@torch.no_grad()
def random_transitions(env, seed: int = 0) -> TensorDictBase:
    """One uniform-random-policy episode per env, as TED transitions."""
    return rollout_to_transitions(rollout_episodes(env, UniformRandomPolicy(env, seed)))
