"""One learner trained from Python: an algorithm's config, an experiment and an env in, the trained
learner and its metrics out (what every training stage runs, and what a notebook calls).

    learner, metrics = fit(MADACConfig(), ExperimentConfig(episodes=100), env, experts=demos,
                           validation=Validation.of_env(eval_env, normalise), out_dir="runs/madac")

The torch seed is set before the learner is built, so ``seed`` fixes its initial weights as well as
the run; the env carries its own seed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch

from ..algos.learner import AgentSpecs, AlgorithmConfig, Learner
from .config import ExperimentConfig
from .episodes import base_env, training_env
from .sources import make_source
from .trainer import Trainer

__all__ = ["fit"]


def fit(
    algo: AlgorithmConfig,
    experiment: ExperimentConfig,
    env,
    *,
    seed: int = 0,
    validation=None,
    dataset=None,
    normalise: Callable | None = None,
    out_dir=None,
    logger=None,
    resume=None,
    extra: Mapping | None = None,
    budget_counts: Mapping | None = None,
    upstream_budgets=(),
    scenario_free: bool = False,
    metrics: Mapping | None = None,
    sized_env=None,
    **learner_data,
) -> tuple[Learner, dict]:
    """Train ``algo``'s learner as ``experiment`` says.

    ``env``: the training env of an online learner (its episode statistics are added when it has
    none), else the env it is sized for; ``sized_env``: another env to size it by and record in
    its checkpoints. ``dataset``: an offline learner's replay buffer; ``learner_data``: what its
    constructor takes besides (``experts=``, ``conditions=``...). The rest are the
    :class:`~fisher_rl.train.trainer.Trainer`'s (``metrics``: more entries of ``metrics.json``)."""
    sized = sized_env if sized_env is not None else base_env(env)
    torch.manual_seed(seed)
    learner = algo.learner(AgentSpecs.of_env(sized), experiment, **learner_data)
    online = learner.SOURCE in ("off_policy", "on_policy")
    tenv = (env if hasattr(env, "base_env") else training_env(env)) if online else None
    source = make_source(learner, tenv, experiment, data=dataset, normalise=normalise)
    trainer = Trainer(
        learner,
        source,
        experiment,
        sized,
        validation=validation,
        out_dir=out_dir,
        seed=seed,
        logger=logger,
        resume=resume,
        extra=extra,
        budget_counts=budget_counts,
        upstream_budgets=upstream_budgets,
        snapshot_every_checkpoint=learner.SOURCE == "off_policy",
        postfix_keys=learner.PROGRESS_KEYS,
        metrics_extra=lambda: {**learner.metrics(), **dict(metrics or {})},
    )
    trainer.scenario_free = scenario_free
    return learner, trainer.run()
