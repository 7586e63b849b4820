"""Deterministic batched evaluation of any policy during or after training.

One episode per env of ``env`` (:func:`~fisher_rl.eval.rollout.rollout_episodes`), reduced to
the six indicators, lambda, the env return (mean over AUVs and per AUV) and, given the expert
dataset's constants, the expert-normalised return (mean and per AUV).  Every training stage
calls :func:`evaluate_policy` for its curves, ``stage=evaluate`` for its tables.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from .rollout import indicators_of_rollout, rollout_episodes

__all__ = ["evaluate_policy", "per_agent_returns"]


def per_agent_returns(td) -> torch.Tensor:
    """``[B, N]`` env return of every AUV over each env's first episode of a rollout."""
    valid = td.get("valid").unsqueeze(-1)
    return (td.get(("next", "agents", "reward")).squeeze(-1) * valid).sum(1)


@torch.no_grad()
def evaluate_policy(
    policy, env, normalise: Callable | None = None, *, return_rollout: bool = False
):
    """Mean indicators of deterministic episodes, one per env of ``env``.

    Keys: the indicators of :func:`~fisher_rl.eval.rollout.indicators_of_rollout` (means over
    episodes), ``return_agent<i>`` per AUV, and with ``normalise(ret) -> float`` also
    ``normalised_return`` and ``normalised_return_agent<i>``.  ``return_rollout=True`` also
    returns the rollout tensordict.
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = rollout_episodes(env, policy)
    ind = indicators_of_rollout(env, td)
    out = {k: float(v.float().mean()) for k, v in ind.items()}
    agent_ret = per_agent_returns(td).mean(0)
    for i, r in enumerate(agent_ret.tolist()):
        out[f"return_agent{i}"] = r
    if normalise is not None:
        out["normalised_return"] = float(normalise(out["return"]))
        for i, r in enumerate(agent_ret.tolist()):
            out[f"normalised_return_agent{i}"] = float(normalise(r))
    return (out, td) if return_rollout else out
