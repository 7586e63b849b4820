"""MASAC: multi-agent SAC with CTDE on the env reward (the paper's reward-engineering baseline).

The same learner as MADAC (:class:`~fisher_rl.algos.off_policy.MultiAgentSAC`) without a
discriminator: each AUV learns from its own eq. 12-15 reward in the run's setting
(``reward=cooperative|mixed|split``), so the critic has one centralised head per AUV
(``share_critic_params=False``: the AUVs' rewards differ in the mixed and split settings).
Terminations are ordinary terminal transitions (no absorbing state: the env reward is defined
there); the critic's absorbing-flag input is always 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from ..choices import RewardSetting
from .common import (
    ABSORBING_KEY,
    ACTION_KEY,
    OBS_KEY,
    REWARD_KEY,
    expand_done_to_agents,
)
from .learner import AgentSpecs
from .off_policy import MultiAgentSAC, SACConfig
from .registry import load_actor_weights, register_policy_loader

__all__ = ["MASACConfig", "MASAC", "env_transitions"]

_KEYS = (
    OBS_KEY,
    ACTION_KEY,
    ("next", *OBS_KEY),
    ("next", *REWARD_KEY),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


@dataclass
class MASACConfig(SACConfig):
    """MASAC hyperparameters: :class:`SACConfig` with one critic head per AUV by default."""

    share_critic_params: bool | None = False

    @classmethod
    def associated_class(cls) -> type[MASAC]:
        return MASAC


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

    def __init__(
        self, cfg: MASACConfig, specs: AgentSpecs, experiment=None, *, reward_setting: str = "mixed"
    ):
        reward_setting = RewardSetting.coerce(reward_setting, "reward")
        super().__init__(cfg, specs, experiment)
        self.reward_setting = str(reward_setting)

    def provenance(self) -> dict:
        return {"reward": self.reward_setting}

    def transitions(self, td: TensorDictBase) -> TensorDictBase:
        return env_transitions(td)

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        return self.sac_update(batch)


@register_policy_loader("masac")
def policy_from_checkpoint(state: dict, env):
    """The trained actor of a MASAC checkpoint, for ``env``."""
    extra = state["extra"]
    agent = MASAC(
        MASACConfig.from_record(extra["config"]),
        AgentSpecs.of_env(env),
        reward_setting=extra.get("reward", "mixed"),
    )
    load_actor_weights(agent, state["modules"])
    return agent.actor
