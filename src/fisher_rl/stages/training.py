"""The one training stage: what every learner's ``stage=<name>`` runs.

A learner's stage is registered with :func:`register_learner`: its config class (the algorithm's
settings under ``algo``, the experiment's under ``experiment``, its data keys beside), the
checkpoint algorithms it writes, and, where its data is more than the env and the demonstrations,
a *data hook* that prepares it (:class:`TrainingData`: an offline dataset, conditioning
trajectories, multi-task validation, provenance). :func:`train_learner` then does the rest for
all of them alike, after BenchMARL's ``Experiment``: the training env (under ``train_conditions``),
the validation suite, the logger, exact resume, and :func:`~fisher_rl.train.fit.fit`: the learner
built from the env's specs (:meth:`~fisher_rl.algos.learner.AlgorithmConfig.learner`), the source
its ``SOURCE`` names (:func:`~fisher_rl.train.sources.make_source`) and one
:class:`~fisher_rl.train.trainer.Trainer` run.

The data every learner may read without a hook: the shared expert file (its normalisation
constants always; its transitions for learners with ``EXPERTS``; its (observation, action) pairs
as the dataset of ``SOURCE = "demonstrations"``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from ..algos.common import ACTION_KEY, OBS_KEY
from ..algos.learner import AgentSpecs
from ..data import load_transitions
from ..train import ExperimentConfig, fit
from ..train.loggers import make_logger
from ..utils.threads import restores_torch_threads
from .common import (
    conditions_record,
    env_for_training,
    resume_checkpoint,
    run_dir,
    training_stage,
    validation_for,
)
from .expert import load_experts, select_experts
from .registry import register_stage

__all__ = [
    "TrainingData",
    "LearnerStage",
    "LearnerStageConfig",
    "LEARNER_STAGES",
    "register_learner",
    "train_learner",
    "demonstration_data",
]


@dataclass
class LearnerStageConfig:
    """The keys every learner's stage has: ``<name>.algo`` (its algorithm's config; a learner's
    stage types it), ``<name>.experiment`` (:class:`~fisher_rl.train.config.ExperimentConfig`), the
    expert file and a checkpoint to continue from."""

    algo: Any = None
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a checkpoint.pt to continue from (or top-level resume=true)


@dataclass
class TrainingData:
    """What a learner trains on besides its env, as its stage prepares it."""

    # for the learner's constructor (experts=, conditions=)
    learner_kwargs: dict = field(default_factory=dict)
    dataset: Any = None  # offline: a replay buffer of the dataset (or of the demonstrations)
    normalisers: dict = field(default_factory=dict)  # {task: ReturnNormaliser}: validation scores
    task_cfgs: dict | None = None  # multi-task validation: {task: its job config}
    validation: Any = None  # a ready validation (a learner with its own measure); None: the suite's
    # the env the learner is sized for and its checkpoints record (None: the training env)
    env: Any = None
    extra: dict = field(default_factory=dict)  # more provenance
    budget_counts: dict = field(default_factory=dict)  # what the run reads besides its own frames
    upstream_budgets: list = field(default_factory=list)  # the budgets of the artefacts it reads
    scenario_free: bool = False  # a multi-task policy: loadable in each task's scenario
    # more entries of metrics.json (e.g. how episodes were selected)
    metrics: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LearnerStage:
    """A learner's stage, as :func:`register_learner` records it."""

    name: str
    config: type
    data: Callable | None = None  # (cfg, st, env, experiment) -> TrainingData
    check: Callable | None = None  # (cfg, st) -> None: refuses bad settings before anything is read
    # (cfg, st) -> the training env (None: the scenario's, env_for_training)
    env: Callable | None = None
    finish: Callable | None = None  # (cfg, st, out_dir, metrics) -> None, after the run
    label: str | None = None  # its name in the summary line


#: stage name -> its :class:`LearnerStage`
LEARNER_STAGES: dict[str, LearnerStage] = {}


def register_learner(
    name: str,
    config: type,
    *,
    algos: tuple[str, ...] | None = None,
    data: Callable | None = None,
    check: Callable | None = None,
    env: Callable | None = None,
    finish: Callable | None = None,
    label: str | None = None,
    as_config: bool = False,
) -> Callable:
    """Register ``stage=<name>`` as the training stage of a learner configured by ``config`` (a
    dataclass with ``algo`` and ``experiment``; see :class:`LearnerStageConfig`). ``algos``: the
    checkpoint algorithms it writes (default: ``(name,)``); ``data``, ``check``, ``env`` and
    ``finish``: the hooks of :class:`LearnerStage`; ``as_config``: the dataclass is its Hydra config
    (no YAML file). Returns the stage function (``fn(cfg, out_dir=None) -> metrics``)."""
    spec = LearnerStage(name, config, data=data, check=check, env=env, finish=finish, label=label)
    LEARNER_STAGES[name] = spec

    def run(cfg: DictConfig, out_dir: Path | None = None) -> dict:
        return train_learner(cfg, name, out_dir)

    caller = inspect.getmodule(inspect.stack()[1].frame)
    run.__module__ = caller.__name__ if caller is not None else __name__
    run.__name__ = run.__qualname__ = f"train_{name}"
    run.__doc__ = f"``stage={name}``: {config.__doc__ or name}"
    return register_stage(name, config, algos=tuple(algos or (name,)), as_config=as_config)(
        training_stage(run)
    )


def demonstration_data(
    cfg: DictConfig, st, env, learner_cls, experiment: ExperimentConfig
) -> TrainingData:
    """The data of a learner without a hook: the shared expert file's normalisation constants, its
    transitions for a learner with ``EXPERTS``, and its (observation, action) pairs as the dataset
    of one with ``SOURCE = "demonstrations"``."""
    expert_td, _, norm, path = load_experts(cfg, st.get("expert_path"))
    data = TrainingData(
        normalisers={str(cfg.scenario): norm},
        extra={"expert_path": str(path), "reward": str(cfg.reward)},
    )
    if not (learner_cls.EXPERTS or learner_cls.SOURCE == "demonstrations"):
        return data
    specs = AgentSpecs.of_env(env)
    demos = select_experts(expert_td, specs.n_agents, specs.obs_dim, cfg.n_experts)
    episodes = (
        int(torch.unique(demos.get("episode")).numel())
        if "episode" in demos.keys()
        else int(cfg.n_experts)
    )
    data.budget_counts = {"expert_episodes": episodes, "expert_frames": int(demos.numel())}
    data.extra["n_experts"] = int(cfg.n_experts)
    if learner_cls.EXPERTS:
        data.learner_kwargs["experts"] = demos
    if learner_cls.SOURCE == "demonstrations":
        data.dataset = load_transitions(
            demos.select(OBS_KEY, ACTION_KEY), batch_size=experiment.batch_size, device=env.device
        )
    return data


@restores_torch_threads
def train_learner(cfg: DictConfig, name: str, out_dir: Path | None = None) -> dict:
    """Train the learner of ``stage=<name>`` with the settings ``cfg.<name>`` (see the module
    docstring); writes ``checkpoint.pt``, the kept policies, ``metrics.json`` and the logs into the
    run directory and returns the metrics."""
    spec = LEARNER_STAGES[name]
    st = cfg[name]
    algo = OmegaConf.to_object(st.algo)
    experiment: ExperimentConfig = OmegaConf.to_object(st.experiment)
    torch.set_num_threads(experiment.num_threads)
    if spec.check is not None:
        spec.check(cfg, st)
    out = run_dir(out_dir)
    # before reading or writing
    resume = resume_checkpoint(cfg, out, st.get("resume"), key=f"{name}.resume")
    learner_cls = algo.associated_class()
    env = spec.env(cfg, st) if spec.env is not None else env_for_training(cfg)
    data = (
        spec.data(cfg, st, env, experiment)
        if spec.data is not None
        else demonstration_data(cfg, st, env, learner_cls, experiment)
    )
    validation = data.validation
    if validation is None and experiment.eval_interval:
        validation = validation_for(
            cfg,
            data.normalisers,
            episodes=experiment.eval_episodes,
            select=experiment.select,
            task_cfgs=data.task_cfgs,
        )
    out.mkdir(parents=True, exist_ok=True)
    learner, metrics = fit(
        algo,
        experiment,
        env,
        seed=cfg.seed,
        validation=validation,
        dataset=data.dataset,
        normalise=next(iter(data.normalisers.values()), None),
        out_dir=out,
        logger=make_logger(out, name, experiment.logger),
        resume=resume,
        extra={**data.extra, **conditions_record(cfg)},
        budget_counts=data.budget_counts,
        upstream_budgets=data.upstream_budgets,
        scenario_free=data.scenario_free,
        metrics=data.metrics,
        sized_env=data.env,
        **data.learner_kwargs,
    )
    if spec.finish is not None:
        spec.finish(cfg, st, out, metrics)
    rate, sel = metrics["updates_per_s"], metrics.get("selection") or {}
    kept = sel.get("score")
    print(
        f"{spec.label or learner.ALGO}: {metrics['episodes']} episodes, {metrics['frames']} "
        f"frames, {metrics['updates']} updates ({'-' if rate is None else f'{rate:.1f}'} "
        f"updates/s) in {metrics['wall_s']:.1f} s; kept: {sel.get('rule', '-')} "
        f"({'-' if kept is None else f'{kept:.3f}'} on validation); checkpoint: "
        f"{out / 'checkpoint.pt'}"
    )
    return metrics
