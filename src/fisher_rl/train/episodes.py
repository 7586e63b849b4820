"""Training envs with TorchRL's episode statistics, and the episode rows a training run logs.

:func:`training_env` wraps a :class:`~fisher_rl.envs.tracking.TrackingEnv` (``num_envs`` envs in
one batch; or a single-AUV env with a root ``"reward"``) with ``StepCounter`` and ``RewardSum``:
each step then carries the episode's length so far (``"step_count"``) and the env return of every
AUV so far (``("agents", "episode_reward")``, or ``"episode_reward"``).
:class:`EpisodeStats` turns a collected batch ``[num_envs, T]`` into one row per finished episode
with tensor operations only: the per-AUV return and length at each ``done``, and the per-episode
sums of any extra per-step signal (e.g. the discriminator's reward), carried across batches.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

__all__ = ["EPISODE_REWARD_KEY", "training_env", "base_env", "EpisodeStats", "segment_sums"]

EPISODE_REWARD_KEY = ("agents", "episode_reward")


def _reward_keys(env) -> tuple:
    """``(reward key, episode reward key)``: the AUVs' own, or a single-AUV env's root ones."""
    if ("agents", "reward") in env.full_reward_spec.keys(True, True):
        return ("agents", "reward"), EPISODE_REWARD_KEY
    return "reward", "episode_reward"


def training_env(env) -> TransformedEnv:
    """``env`` with ``StepCounter`` and ``RewardSum`` over its reward (``("agents", "reward")``)."""
    reward, episode = _reward_keys(env)
    return TransformedEnv(
        env, Compose(StepCounter(), RewardSum(in_keys=[reward], out_keys=[episode]))
    )


def base_env(env):
    """The :class:`TrackingEnv` under any transforms."""
    return env.base_env if isinstance(env, TransformedEnv) else env


def segment_sums(
    values: torch.Tensor, done: torch.Tensor, carry: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-episode sums of ``values`` ``[B, T, N]`` with episode ends ``done`` ``[B, T]``.

    Returns ``(sums at each step [B, T, N], carry [B, N])``: ``sums[:, t]`` is the sum since the
    episode's start (``carry`` holds what the episodes in flight summed in earlier batches), and
    the new carry is what the episodes still in flight at the batch's end have summed."""
    c = torch.cumsum(values, dim=1)  # [B, T, N]
    b, t = done.shape
    steps = torch.arange(t, device=done.device).expand(b, t)
    # the last done strictly before each step (-1: none in this batch)
    last = torch.where(done, steps, torch.full_like(steps, -1))
    before = torch.cat(
        (torch.full_like(last[:, :1], -1), torch.cummax(last, dim=1).values[:, :-1]), dim=1
    )
    base = torch.where(
        (before >= 0).unsqueeze(-1),
        torch.gather(c, 1, before.clamp_min(0).unsqueeze(-1).expand_as(c)),
        -carry.unsqueeze(1).expand_as(c),
    )
    sums = c - base
    new_carry = torch.where(
        done[:, -1:].unsqueeze(-1), torch.zeros_like(sums[:, -1:]), sums[:, -1:]
    ).squeeze(1)
    return sums, new_carry


class EpisodeStats:
    """The rows of the episodes that end in each collected batch.

    ``normalise(returns)`` maps mean-over-AUV env returns (a tensor) to expert-normalised values.
    ``carry`` (``{signal: [num_envs, N]}``) is part of a run's state: checkpoint it to resume."""

    def __init__(self, normalise: Callable | None = None):
        self.normalise = normalise
        self.carry: dict[str, torch.Tensor] = {}

    def state_dict(self) -> dict:
        return {k: v.clone() for k, v in self.carry.items()}

    def load_state_dict(self, state: Mapping) -> None:
        self.carry = {k: v.clone() for k, v in state.items()}

    def rows(
        self, batch: TensorDictBase, signals: Mapping[str, torch.Tensor] | None = None
    ) -> list[dict]:
        """``batch`` ``[B, T]`` from a :func:`training_env` collector; ``signals``:
        ``{name: [B, T, N]}``."""
        done = batch.get(("next", "done")).squeeze(-1)  # [B, T]
        if batch.ndim == 1:
            done, batch = done.unsqueeze(0), batch.unsqueeze(0)
        cols: dict[str, torch.Tensor] = {}
        for name, v in (signals or {}).items():
            v = v.reshape(*done.shape, -1).float()
            carry = self.carry.get(name)
            if carry is None or carry.shape != (done.shape[0], v.shape[-1]):
                carry = v.new_zeros(done.shape[0], v.shape[-1])
            sums, self.carry[name] = segment_sums(v, done, carry)
            cols[name] = sums[done]  # [E, N]
        if not bool(done.any()):
            return []
        if ("next", *EPISODE_REWARD_KEY) in batch.keys(True, True):
            ret = batch.get(("next", *EPISODE_REWARD_KEY)).squeeze(-1)[done]  # [E, N]
        else:  # a single-AUV env: its root episode reward [B, T, 1]
            ret = batch.get(("next", "episode_reward"))[done]  # [E, 1]
        cols["env_return"] = ret
        length = batch.get(("next", "step_count")).squeeze(-1)[done].float()
        table = {"length": length}
        for name, v in cols.items():
            table[name] = v.mean(-1)
            for i in range(v.shape[-1]):
                table[f"{name}_agent{i}"] = v[:, i]
        if self.normalise is not None:
            table["normalised_return"] = self.normalise(table["env_return"])
        # the finished episodes in time order (then env order), as rows of plain numbers
        t_idx = torch.arange(done.shape[1], device=done.device).expand_as(done)[done]
        e_idx = torch.arange(done.shape[0], device=done.device).unsqueeze(1).expand_as(done)[done]
        order = torch.argsort(t_idx * done.shape[0] + e_idx)
        lists = {k: v[order].tolist() for k, v in table.items()}
        n = len(order)
        return [{k: float(lists[k][j]) for k in lists} for j in range(n)]
