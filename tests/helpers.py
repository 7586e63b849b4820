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
    "name": "short",
    "obstacles": [{"center": [30.0, 14.0], "radius": 4.0}],
    "target": {
        "start": [0.0, 0.0],
        "heading_deg": 0.0,
        "speed": 1.2,
        "path": [{"kind": "line", "length": 100.0}],
    },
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
    meta = {
        "kind": "expert_demonstrations",
        "expert_version": EXPERT_VERSION,
        "normalisation": consts,
        **(meta or {}),
    }
    return scen, write_dataset(Path(d) / "experts.mcap", td, meta, **write_kw), td, meta


def one_env(overrides) -> list[str]:
    """Hydra overrides with ``num_envs=1`` unless they set it: the tests' tiny ``frames_per_batch``
    budgets are not multiples of the default number of training envs."""
    overrides = list(overrides)
    if not any(o.split("=", 1)[0].lstrip("+~") == "num_envs" for o in overrides):
        overrides.insert(0, "num_envs=1")
    return overrides


def split_settings(algo_cls, settings: dict):
    """``(algorithm config, ExperimentConfig)`` of keyword ``settings``, each key to
    the class it belongs to."""
    from dataclasses import fields

    from fisher_rl.train import ExperimentConfig

    own = {f.name for f in fields(algo_cls)}
    return (
        algo_cls(**{k: v for k, v in settings.items() if k in own}),
        ExperimentConfig(**{k: v for k, v in settings.items() if k not in own}),
    )


def stage_overrides(stage: str, algo_cls, settings: dict) -> list[str]:
    """Hydra overrides of keyword ``settings``: ``<stage>.algo.<key>`` for the algorithm's own keys,
    ``<stage>.experiment.<key>`` for the others."""
    from dataclasses import fields

    own = {f.name for f in fields(algo_cls)}
    return [f"{stage}.{'algo' if k in own else 'experiment'}.{k}={v}" for k, v in settings.items()]


def train(
    algo_cls,
    env,
    experts=None,
    *,
    seed: int = 0,
    out_dir=None,
    n_experts: int | None = None,
    eval_env=None,
    normalise=None,
    run_logger=None,
    resume=None,
    **settings,
):
    """Train ``algo_cls``'s learner on ``env`` with ``settings`` (algorithm and experiment keys
    mixed), validated on ``eval_env``'s episodes, from the first ``n_experts`` expert episodes when
    given, logging to ``run_logger`` (a logger object; ``logger`` is the experiment's setting)."""
    from fisher_rl.eval.validation import Validation
    from fisher_rl.stages.expert import select_experts
    from fisher_rl.train import fit

    algo, ex = split_settings(algo_cls, settings)
    data = {}
    if experts is not None:
        data["experts"] = select_experts(experts, env.n_agents, env.obs_dim, n_experts)
    validation = Validation.of_env(eval_env, normalise, ex.select) if eval_env is not None else None
    return fit(
        algo,
        ex,
        env,
        seed=seed,
        out_dir=out_dir,
        validation=validation,
        logger=run_logger,
        resume=resume,
        **data,
    )
