"""What several test modules share: a stand-in tracker, a short scenario and its expert file."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

import fisher_rl
from fisher_rl.data import write_dataset
from fisher_rl.experts.apf import APFConfig, velocity_to_command
from fisher_rl.experts.demos import EXPERT_VERSION, ExpertPolicy
from fisher_rl.experts.generate import expert_demonstrations, random_transitions
from fisher_rl.experts.normalisation import normalisation_constants

APF = APFConfig()

#: a 60-step scenario with one obstacle: training smoke runs take seconds on it
SHORT_SCENARIO = {
    "name": "short", "obstacles": [{"center": [30.0, 14.0], "radius": 4.0}],
    "target": {"start": [0.0, 0.0], "heading_deg": 0.0, "speed": 1.2, "path": [{"kind": "line", "length": 100.0}]},
    "max_steps": 60,
}


def ideal_tracker(eta, nu, goal, goal_vel):
    """Stand-in for the learned point-reaching policy: steer the velocity towards the goal."""
    return velocity_to_command(goal_vel + 1.0 * (goal - eta[..., :2]), eta[..., 2], APF)


def short_expert_file(d: Path, *, max_steps: int = 60, meta: dict | None = None, **write_kw):
    """Write the short scenario's YAML and 2 ideal-tracker expert episodes (with normalisation
    constants) into ``d``; returns ``(scenario yaml, dataset path, transitions, metadata)``."""
    scen = Path(d) / "short.yaml"
    OmegaConf.save(OmegaConf.create({**SHORT_SCENARIO, "max_steps": max_steps}), scen)
    env = fisher_rl.make_env(str(scen), num_envs=2, start_jitter=0.5)
    td, _ = expert_demonstrations(env, ExpertPolicy.for_env(env, tracker=ideal_tracker))
    rnd = random_transitions(fisher_rl.make_env(str(scen), num_envs=2, seed=3))
    consts = normalisation_constants(td, rnd, env.scenario.obstacles, env.reward_cfg)
    meta = {"kind": "expert_demonstrations", "expert_version": EXPERT_VERSION, "normalisation": consts, **(meta or {})}
    return scen, write_dataset(Path(d) / "experts.mcap", td, meta, **write_kw), td, meta


def one_env(overrides) -> list[str]:
    """Hydra overrides with ``num_envs=1`` unless they set it: the tests' tiny ``frames_per_batch``
    budgets are not multiples of the default number of training envs."""
    overrides = list(overrides)
    if not any(o.split("=", 1)[0].lstrip("+~") == "num_envs" for o in overrides):
        overrides.insert(0, "num_envs=1")
    return overrides
