"""What every stage needs: the scenario and the env from the config (the training env under
``train_conditions``), the run directory, the checkpoint it continues, the validation suite."""

from __future__ import annotations

import functools
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError

from ..algos.registry import load_policy
from ..config import EnvConfig, ScenarioConfig, load_scenario_config
from ..envs.scenarios import build_scenario
from ..envs.tracking import TrackingEnv
from ..eval.suites import check_training_seed, load_suite, training_guard
from ..eval.validation import Validation
from ..experts.demos import ExpertPolicy
from ..sim.dynamics import FossenParams

__all__ = [
    "env_from_config",
    "env_for_training",
    "suite_conditions",
    "conditions_record",
    "run_dir",
    "scenario_of",
    "scenario_config_dict",
    "scenario_metadata",
    "config_dict",
    "resume_checkpoint",
    "EXPERTS",
    "policy_for",
    "training_stage",
    "suite_env",
    "validation_for",
]

#: the policy source that stands for the sim2sim expert (``evaluate.policy=experts``,
#: ``dataset.checkpoint=experts``)
EXPERTS = "experts"


def policy_for(source, env, **expert_options):
    """The env policy of a checkpoint path (checked against ``env``), or the sim2sim expert for
    :data:`EXPERTS` (``expert_options`` go to ``ExpertPolicy.for_env``, e.g. ``reanchor_m``)."""
    if str(source) == EXPERTS:
        return ExpertPolicy.for_env(env, **expert_options)
    if expert_options:
        raise ValueError(
            f"{source}: expert options {sorted(expert_options)} apply to the sim2sim expert only"
        )
    return load_policy(source, env)


def same_setting(cfg: DictConfig, root: str, value, alias: str) -> None:
    """A setting has one source of truth, the root key ``root``; ``alias`` (a stage's or the env's
    field) reads it through an interpolation. Refuse a run where the alias was set on its own."""
    if str(value) != str(cfg[root]):
        raise ValueError(
            f"{alias}={value} disagrees with {root}={cfg[root]}: set `{root}` ({alias} reads it)"
        )


def env_from_config(
    cfg: DictConfig, num_envs: int | None = None, seed: int | None = None, **env_overrides
) -> TrackingEnv:
    """The :class:`TrackingEnv` that ``cfg`` describes (``cfg.reward`` picks the setting);
    ``env_overrides`` replace fields of ``cfg.env`` (e.g. the experts' disturbances)."""
    env_cfg: EnvConfig = OmegaConf.to_object(cfg.env)
    same_setting(cfg, "reward", env_cfg.reward.setting, "env.reward.setting")
    for k, v in env_overrides.items():
        if not hasattr(env_cfg, k):
            raise ValueError(f"unknown env option {k!r}")
        setattr(env_cfg, k, v)
    dyn: FossenParams = OmegaConf.to_object(cfg.dynamics)
    scen = build_scenario(scenario_of(cfg), cfg.n_agents, env_cfg.dt)
    return TrackingEnv(
        scen,
        n_agents=cfg.n_agents,
        num_envs=num_envs or cfg.num_envs,
        cfg=env_cfg,
        dynamics=dyn,
        seed=cfg.seed if seed is None else seed,
        device=cfg.device,
    )


def suite_conditions(cfg: DictConfig) -> dict[str, float]:
    """The env options of the validation suite's perturbation family for ``cfg``'s scenario (its
    perturbations only: the episodes are drawn from the caller's seed, never the suite's)."""
    name = build_scenario(scenario_of(cfg), cfg.n_agents, float(cfg.env.dt)).name
    return load_suite(cfg.validation_suite, name, purpose="validation").env_options()


def env_for_training(
    cfg: DictConfig, num_envs: int | None = None, seed: int | None = None
) -> TrackingEnv:
    """The env a learner trains in (or stage 1's offline rollouts run in): :func:`env_from_config`
    under ``cfg.train_conditions``, the nominal scenario or the validation suite's perturbation
    family drawn per episode from ``seed`` (default: the training seed)."""
    overrides = (
        suite_conditions(cfg) if str(cfg.get("train_conditions", "nominal")) == "suite" else {}
    )
    return env_from_config(cfg, num_envs=num_envs, seed=seed, **overrides)


def conditions_record(cfg: DictConfig) -> dict:
    """What a training run's provenance adds about its conditions: nothing for the nominal ones (the
    records of runs from before the setting stay as they were)."""
    cond = str(cfg.get("train_conditions", "nominal"))
    return {} if cond == "nominal" else {"train_conditions": cond}


def training_stage(fn):
    """Mark ``fn(cfg)`` as a stage that trains or makes training data: it refuses training seeds
    that could meet an evaluation suite's, and runs inside
    :func:`~fisher_rl.eval.suites.training_guard`, so no test suite can be read from it."""

    @functools.wraps(fn)
    def run(cfg: DictConfig, *args, **kwargs):
        check_training_seed("seed", cfg.seed)
        check_training_seed("expert_seed", cfg.expert_seed)
        with training_guard():
            return fn(cfg, *args, **kwargs)

    run.trains = True
    return run


def suite_env(cfg: DictConfig, suite, episodes: int | None = None) -> TrackingEnv:
    """The env of a suite's episodes for ``cfg``'s scenario: ``episodes`` (default: the suite's)
    envs seeded with the suite's seed, with its perturbations."""
    return env_from_config(
        cfg, num_envs=episodes or suite.episodes, seed=suite.seed, **suite.env_options()
    )


def validation_for(
    cfg: DictConfig,
    normalisers: dict,
    *,
    episodes: int | None = None,
    select: str = "best",
    task_cfgs: dict | None = None,
):
    """The :class:`~fisher_rl.eval.validation.Validation` of a training run: one env per task
    (default: the run's scenario) built from the validation suite ``cfg.validation_suite``."""
    task_cfgs = task_cfgs or {str(cfg.scenario): cfg}
    envs, suite = {}, None
    for task, tcfg in task_cfgs.items():
        name = build_scenario(scenario_of(tcfg), tcfg.n_agents, float(tcfg.env.dt)).name
        suite = load_suite(cfg.validation_suite, name, purpose="validation")
        envs[task] = suite_env(tcfg, suite, episodes)
    record = suite.record() if suite is not None else {}
    if episodes:
        record["episodes"] = int(episodes)
    return Validation(envs, normalisers, record, select)


def run_dir(out_dir=None) -> Path:
    """Where a stage writes: ``out_dir`` when its caller names one (the pipeline names each step's
    artefact directory), else Hydra's output directory for this job (the cwd when not run under
    Hydra: tests, notebooks)."""
    if out_dir is not None:
        return Path(out_dir)
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except Exception:  # not under Hydra
        return Path.cwd()


def scenario_of(cfg: DictConfig) -> ScenarioConfig:
    """The job's scenario: ``cfg.scenario_config``, the file ``cfg.scenario`` names as Hydra
    resolved it (the one place a stage reads a scenario; a task's config with another ``scenario``
    resolves its own). A scenario that cannot be read fails with its loader's own one-line error."""
    try:
        return cfg.scenario_config
    except InterpolationResolutionError:
        # OmegaConf wraps the loader's error and drops it: ask it again
        load_scenario_config(str(cfg.scenario))
        raise


def scenario_config_dict(cfg: DictConfig) -> dict:
    """The job's resolved scenario config (geometry, target path, starts) as plain data: what
    artefacts made in that scenario are keyed and checked by."""
    return OmegaConf.to_container(scenario_of(cfg), resolve=True, enum_to_str=True)


def scenario_metadata(env: TrackingEnv, cfg: DictConfig) -> dict:
    """What a dataset must carry about the world it was recorded in."""
    return {
        "name": env.scenario.name,
        "obstacles": env.scenario.obstacles.cpu().tolist(),
        "config": scenario_config_dict(cfg),
    }


def config_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


def resume_checkpoint(
    cfg: DictConfig,
    out_dir,
    explicit: str | None = None,
    *,
    key: str = "resume",
    name: str = "checkpoint.pt",
) -> str | None:
    """The checkpoint a training stage continues from: ``explicit`` (its ``<stage>.resume``, a path,
    named ``key`` in errors) if set; with
    ``resume=true`` the ``checkpoint.pt`` in the run's own directory ``out_dir`` (a killed run is
    continued by running it again into its directory: ``hydra.run.dir=<run> resume=true``, or the
    same ``hydra.sweep.dir`` for a sweep, whose job directories are named by their overrides);
    ``None`` for a fresh run, which refuses a directory that already holds a run's checkpoint
    (starting afresh there would overwrite that run's checkpoint, best policy and curves)."""
    if explicit:
        if not Path(explicit).is_file():
            raise FileNotFoundError(f"{key}={explicit}: no such checkpoint")
        return str(explicit)
    ck = Path(out_dir) / name
    if not cfg.get("resume", False):
        if ck.is_file():
            raise FileExistsError(
                f"{ck} holds an earlier run of this job: pass resume=true to continue it, "
                "or give the new run another directory (hydra.run.dir / hydra.sweep.dir)"
            )
        return None
    if not ck.is_file():
        raise FileNotFoundError(
            f"resume=true: no {name} in this run's directory {out_dir}; run it again into "
            "the directory of the run to continue (hydra.run.dir=<that run>)"
        )
    return str(ck)
