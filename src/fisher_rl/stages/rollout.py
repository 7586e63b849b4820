"""``stage=rollout``: the pursuit policy in a scenario, its indicators and a trajectory plot."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from ..choices import RolloutPolicy
from ..eval.plots import plot_rollout
from ..eval.rollout import indicators_of_rollout, rollout_episodes
from ..eval.tables import format_table, summarize
from ..experts.pursuit import PursuitPolicy
from ..utils.io import atomic_write_text, json_safe
from .common import env_from_config, run_dir
from .registry import register_stage

__all__ = ["RolloutStageConfig", "run_rollout"]


@dataclass
class RolloutStageConfig:
    """``stage=rollout``: run the hand-written pursuit policy and report the indicators."""

    policy: RolloutPolicy = RolloutPolicy.pursuit
    episodes: int = 1
    plot: bool = True
    slot_distance: float = 12.0  # the pursuit policy's tracking radius (m)
    gain: float = 0.8  # the pursuit policy's position gain (1/s)


@register_stage("rollout", RolloutStageConfig)
def run_rollout(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.rollout
    if st.episodes < 1:
        raise ValueError(f"rollout.episodes must be >= 1, got {st.episodes}")
    # rollout.policy is a RolloutPolicy: the schema refuses any other name
    # when the config is composed
    env = env_from_config(cfg, num_envs=st.episodes)
    policy = PursuitPolicy.for_env(env, slot_distance=st.slot_distance, k_attract=st.gain)
    td = rollout_episodes(env, policy)
    summary = summarize(indicators_of_rollout(env, td))
    title = (
        f"pursuit policy, scenario {env.scenario.name}, N = {env.n_agents}, "
        f"{st.episodes} episode(s), reward = {cfg.reward}"
    )
    print(format_table(summary, title))
    out = run_dir(out_dir)
    atomic_write_text(out / "indicators.json", json.dumps(json_safe(summary), indent=2))
    if st.plot:
        png = plot_rollout(
            env, td, out / "trajectory.png", title=f"Scenario {env.scenario.name}: pursuit policy"
        )
        print(f"trajectory plot: {png}")
    return summary
