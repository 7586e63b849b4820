"""MASAC: multi-agent SAC with CTDE on the env reward (the paper's reward-engineering baseline).

The same learner as MADAC (:class:`~fisher_rl.algos.off_policy.MultiAgentSAC`) without a
discriminator: each AUV learns from its own eq. 12-15 reward in the run's setting
(``reward=cooperative|mixed|split``), so the critic has one centralised head per AUV
(``share_critic_params=False``: the AUVs' rewards differ in the mixed and split settings).
Terminations are ordinary terminal transitions (no absorbing state: the env reward is defined
there); the critic's absorbing-flag input is always 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from ..envs.rewards import REWARD_SETTINGS
from ..utils.threads import restores_torch_threads
from .common import (
    ABSORBING_KEY,
    ACTION_KEY,
    OBS_KEY,
    REWARD_KEY,
    config_from,
    expand_done_to_agents,
)
from .off_policy import MultiAgentSAC, SACConfig, train_off_policy
from .registry import load_actor_weights, register_policy_loader

__all__ = ["MASACConfig", "MASAC", "train_masac", "env_transitions"]

_KEYS = (OBS_KEY, ACTION_KEY, ("next", *OBS_KEY), ("next", *REWARD_KEY), ("next", "done"), ("next", "terminated"),
         ("next", "truncated"))


@dataclass
class MASACConfig(SACConfig):
    """MASAC hyperparameters: :class:`SACConfig` with one critic head per AUV by default."""

    share_critic_params: bool | None = False


def env_transitions(td: TensorDictBase) -> TensorDictBase:
    """Flat env transitions ``[T]`` -> SAC rows: the training keys, a zero absorbing flag (the
    shared critic's input) and the root done flags expanded to ``("next", "agents", ...)``."""
    td = td.reshape(-1).select(*_KEYS, strict=False)
    obs = td.get(OBS_KEY)
    zero = obs.new_zeros(*obs.shape[:-1], 1)
    td.set(ABSORBING_KEY, zero)
    td.set(("next", *ABSORBING_KEY), zero.clone())
    return expand_done_to_agents(td, obs.shape[-2])


class MASAC(MultiAgentSAC):
    """Multi-agent SAC on each AUV's env reward."""

    ALGO = "masac"

    def __init__(self, cfg: MASACConfig, obs_dim: int, n_agents: int, low, high, device="cpu",
                 reward_setting: str = "mixed"):
        if reward_setting not in REWARD_SETTINGS:
            raise ValueError(f"unknown reward setting {reward_setting!r}; expected one of {tuple(REWARD_SETTINGS)}")
        super().__init__(cfg, obs_dim, n_agents, low, high, device=device)
        self.reward_setting = reward_setting

    def provenance(self) -> dict:
        return {"reward": self.reward_setting}

    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        return env_transitions(td)

    def update(self, batch: TensorDictBase, expert=None) -> dict[str, float]:
        return self.sac_update(batch)


@restores_torch_threads
def train_masac(cfg, env, *, seed: int = 0, out_dir=None, normalise: Callable | None = None, eval_env=None,
                validation=None, logger=None, resume=None, extra: dict | None = None) -> tuple[MASAC, dict]:
    """Train MASAC on ``env``'s own reward (its ``reward_cfg.setting``); see
    :func:`~fisher_rl.algos.off_policy.train_off_policy` for the loop and the outputs."""
    cfg = config_from(MASACConfig, cfg)
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(seed)
    agent = MASAC(cfg, env.obs_dim, env.n_agents, env._act_low, env._act_high, device=env.device,
                  reward_setting=env.reward_cfg.setting)
    metrics = train_off_policy(agent, env, seed=seed, out_dir=out_dir, normalise=normalise, eval_env=eval_env,
                               validation=validation, logger=logger, resume=resume, extra=extra)
    return agent, metrics


@register_policy_loader("masac")
def policy_from_checkpoint(state: dict, env):
    """The trained actor of a MASAC checkpoint, for ``env``."""
    extra = state["extra"]
    agent = MASAC(MASACConfig(**extra["config"]), env.obs_dim, env.n_agents, env._act_low, env._act_high,
                  device=env.device, reward_setting=extra.get("reward", "mixed"))
    load_actor_weights(agent, state["modules"])
    return agent.actor
