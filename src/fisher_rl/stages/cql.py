"""``stage=cql``: the CQL offline baseline of FISHER stage 2.

Trains :class:`~fisher_rl.algos.cql.CQL` on the one training stage (its data hook is
:func:`cql_data`) on the union of the offline datasets of
``cql.tasks`` (scenario ids; default: the run's ``scenario``) and evaluates the policy in each
task's env.  Dataset ``i`` is ``cql.dataset_paths[i]`` (one path per task; without ``tasks``
every path is a dataset of the run's scenario), by default the scenario's stage-1 dataset
``<paths.data>/madac_scenario<id>_n<N>.mcap`` (written by ``stage=dataset``).  The reward of
every AUV is recomputed from the recorded positions in the run's ``reward`` setting.
Normalisation constants are those of each task's expert file
(:func:`~fisher_rl.stages.expert.ensure_expert_dataset`).

Writes into the run directory ``checkpoint.pt`` (periodic + final; ``cql.resume`` continues
one), ``metrics.json`` and TorchRL logs (``cql/scalars/*.csv`` or TensorBoard).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from ..algos.common import OBS_KEY
from ..algos.cql import CQLConfig, dataset_returns, offline_transitions
from ..data import dataset_info, load_transitions, read_dataset
from ..experts.normalisation import ReturnNormaliser
from ..train.config import ExperimentConfig, experiment
from .common import env_from_config
from .expert import ensure_expert_dataset
from .training import TrainingData, register_learner

__all__ = ["CQLStageConfig", "cql_data", "default_dataset_path", "train_cql"]


@dataclass
class CQLStageConfig:
    """``cql.*``: hyperparameters under ``algo``, data, tasks and resume beside them."""

    algo: CQLConfig = field(default_factory=CQLConfig)
    # in updates: 100,000, a validation every 5,000 (one episode per task), a checkpoint every
    # 10,000, the training losses logged every 100
    experiment: ExperimentConfig = experiment(
        updates=100_000,
        eval_interval=5000,
        eval_episodes=1,
        checkpoint_interval=10_000,
        log_interval=100,
    )
    # offline datasets (their union is trained on); default: each task's stage-1 dataset
    dataset_paths: list[str] | None = None
    # scenario ids trained together and evaluated on; default: [scenario]
    tasks: list[str] | None = None
    resume: str | None = None  # a CQL checkpoint.pt to continue from


def default_dataset_path(cfg: DictConfig) -> Path:
    """``<paths.data>/madac_scenario<id>_n<N>.mcap``: the scenario's stage-1 dataset."""
    return (
        Path(cfg.paths.data) / f"madac_scenario{Path(str(cfg.scenario)).stem}_n{cfg.n_agents}.mcap"
    )


def _task_cfg(cfg: DictConfig, task: str) -> DictConfig:
    return OmegaConf.merge(cfg, {"scenario": str(task)})


def _datasets(cfg: DictConfig) -> list[tuple[str, Path]]:
    """``(task, path)`` of every dataset to train on."""
    st = cfg.cql
    tasks = [str(t) for t in st.tasks] if st.tasks else None
    paths = [Path(p) for p in st.dataset_paths] if st.dataset_paths else None
    if tasks is not None and paths is not None and len(tasks) != len(paths):
        raise ValueError(
            f"cql.dataset_paths has {len(paths)} entries but cql.tasks has {len(tasks)}: "
            "give one dataset per task"
        )
    if paths is None:
        out = []
        for task in tasks or [str(cfg.scenario)]:
            path = default_dataset_path(_task_cfg(cfg, task))
            if not path.exists():
                raise FileNotFoundError(
                    f"{path}: no offline dataset for scenario {task}; make it with `python -m "
                    f"fisher_rl stage=dataset dataset.checkpoint=<checkpoint.pt> scenario={task} "
                    f"n_agents={cfg.n_agents}` or pass cql.dataset_paths=[...]"
                )
            out.append((task, path))
        return out
    return list(zip(tasks or [str(cfg.scenario)] * len(paths), paths, strict=True))


def cql_data(cfg: DictConfig, st, env, ex: ExperimentConfig) -> TrainingData:
    """CQL's data: the union of its tasks' datasets as transitions with the reward of ``cfg.reward``
    recomputed, each task's normaliser and the datasets' own returns, its validation per task."""
    datasets = _datasets(cfg)
    tasks, rows, scores = {}, [], {}
    for task in dict.fromkeys(t for t, _ in datasets):
        tcfg = _task_cfg(cfg, task)
        meta = dataset_info(ensure_expert_dataset(tcfg, 1)).metadata
        tasks[task] = (tcfg, ReturnNormaliser.of(meta.get("normalisation"), cfg.reward))
    for task, path in datasets:
        tenv = env_from_config(tasks[task][0])  # the task's obstacles and reward setting
        if dataset_info(path).metadata.get("action_label") == "clean":
            # DART: s' follows another action
            raise ValueError(
                f"{path}: its actions are DART labels (action_label=clean), not the actions that "
                f"produced the next states; CQL needs dynamics-consistent transitions"
            )
        td = read_dataset(path)
        shape = tuple(td.get(OBS_KEY).shape[1:])
        if shape != (env.n_agents, env.obs_dim):
            raise ValueError(
                f"{path}: observations are {list(shape)} per step but the env's are "
                f"{[env.n_agents, env.obs_dim]} (another N or observation layout)"
            )
        tr = offline_transitions(td, tenv.reward_cfg, tenv.scenario.obstacles)
        ret = dataset_returns(tr, td.get("episode")).mean(0)  # [N], mean over episodes
        norm = tasks[task][1]
        s = scores.setdefault(task, {"return": [], "normalised_return": [], "steps": 0})
        s["return"].append(float(ret.mean()))
        s["steps"] += tr.shape[0]
        if norm is not None:
            s["normalised_return"].append(float(norm(float(ret.mean()))))
        rows.append(tr)
        print(
            f"cql: {path} ({task}): {tr.shape[0]} transitions, dataset return "
            f"{float(ret.mean()):.1f}"
            + (f" (normalised {s['normalised_return'][-1]:.3f})" if norm is not None else "")
        )
    dataset_scores = {}
    for task, s in scores.items():  # a task's score: the mean over its datasets
        d = {"return": sum(s["return"]) / len(s["return"]), "steps": s["steps"]}
        if s["normalised_return"]:
            d["normalised_return"] = sum(s["normalised_return"]) / len(s["normalised_return"])
        dataset_scores[task] = d
    buffer = load_transitions(
        torch.cat(rows, 0) if len(rows) > 1 else rows[0],
        batch_size=ex.batch_size,
        device=env.device,
    )
    return TrainingData(
        learner_kwargs={"dataset_scores": dataset_scores},
        dataset=buffer,
        normalisers={t: n for t, (_, n) in tasks.items()},
        task_cfgs={t: c for t, (c, _) in tasks.items()},
        extra={
            "tasks": list(tasks),
            "reward": cfg.reward,
            "dataset_paths": [str(p) for _, p in datasets],
        },
        budget_counts={"dataset_frames": int(sum(s["steps"] for s in scores.values()))},
        upstream_budgets=[dataset_info(p).metadata.get("budget") for _, p in datasets],
    )


train_cql = register_learner(
    "cql", CQLStageConfig, data=cql_data, env=lambda cfg, st: env_from_config(cfg), label="CQL"
)
