"""``stage=maigdt``: FISHER stage 2, offline MAIGDT on the stage-1 dataset(s), no reward function.

Reads the offline datasets ``maigdt.dataset_paths`` (default: one per task,
``<paths.data>/madac_scenario<id>_n<N>.mcap``, written by ``stage=dataset``), samples slices of
``2K - 1`` steps within episodes (:func:`~fisher_rl.data.load_sequences`) and trains
:class:`~fisher_rl.algos.maigdt.MAIGDT` on the one training stage (its data hook is
:func:`maigdt_data`).  ``maigdt.tasks`` (scenario ids, default
``[scenario]``) trains one model on the union of the tasks' datasets and evaluates it on each
task, conditioned on that task's expert trajectory (its expert file: ``maigdt.expert_paths`` or
:func:`~fisher_rl.stages.expert.ensure_expert_dataset`).  Writes ``checkpoint.pt``,
``metrics.json`` and TorchRL logs (``maigdt/scalars/...``) into the run directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from ..algos.common import OBS_KEY
from ..algos.madac import discriminator_from_checkpoint
from ..algos.maigdt import MAIGDTConfig, observation_stats
from ..algos.maigdt_data import (
    DROP_KEY,
    conditioning_trajectory,
    drop_flagged_steps,
    episode_scores,
    keep_best_episodes,
    read_offline_datasets,
    slice_start_weights,
    with_mirror_images,
)
from ..data import dataset_info, load_sequences
from ..experts.normalisation import ReturnNormaliser
from ..train.config import ExperimentConfig, experiment
from .common import env_from_config
from .expert import ensure_expert_dataset
from .training import TrainingData, register_learner

__all__ = ["MAIGDTStageConfig", "maigdt_data", "default_dataset_path", "train_maigdt"]


@dataclass
class MAIGDTStageConfig:
    """``stage=maigdt``: hyperparameters under ``algo``; tasks and data paths beside them."""

    algo: MAIGDTConfig = field(default_factory=MAIGDTConfig)
    # in updates: 5000, a validation every 250 (4 episodes per task), a checkpoint every 1000, the
    # training losses logged every 50; 64 sequences per update
    experiment: ExperimentConfig = experiment(
        updates=5000,
        eval_interval=250,
        eval_episodes=4,
        checkpoint_interval=1000,
        log_interval=50,
        batch_size=64,
    )
    tasks: list[str] | None = None  # scenario ids trained together (default: [scenario])
    # default: <paths.data>/madac_scenario<task>_n<N>.mcap per task
    dataset_paths: list[str] | None = None
    expert_paths: list[str] | None = None  # one per task; default: the tasks' shared expert files
    resume: str | None = None  # a checkpoint.pt to continue from
    # reward-free data selection (our addition): a MADAC / MAIDAC checkpoint whose discriminator
    # scores every dataset episode (mean policy reward log D - log(1 - D) over its steps), and
    # the fraction of episodes kept, best first (1.0: all, no ranking)
    rank_by: str | None = None
    rank_keep: float = 1.0
    # safety curation (our addition): drop the steps of executed-action datasets from this many
    # seconds before an AUV comes within d_safe of an obstacle edge until it is out again (the
    # actions that led there are not to be imitated); the rest of each episode is kept as separate
    # runs. DART files (action_label: clean) are kept whole. None: keep every step
    unsafe_lead_s: float | None = None


def _task_cfg(cfg: DictConfig, task: str) -> DictConfig:
    c = cfg.copy()
    c.scenario = str(task)
    return c


def default_dataset_path(cfg: DictConfig, task: str | None = None) -> Path:
    name = Path(str(task if task is not None else cfg.scenario)).stem
    return Path(cfg.paths.data) / f"madac_scenario{name}_n{cfg.n_agents}.mcap"


def _dataset_paths(cfg: DictConfig, tasks: list[str]) -> list[Path]:
    st = cfg.maigdt
    if st.dataset_paths:
        paths = [Path(p) for p in st.dataset_paths]
        for p in paths:
            if not p.is_file():
                raise FileNotFoundError(f"{p}: no such dataset (maigdt.dataset_paths)")
        return paths
    paths = [default_dataset_path(cfg, t) for t in tasks]
    for task, p in zip(tasks, paths, strict=True):
        if not p.is_file():
            raise FileNotFoundError(
                f"{p}: no offline dataset for scenario {task}; make it with `python -m fisher_rl "
                f"stage=dataset dataset.checkpoint=<checkpoint.pt> scenario={task} "
                f"n_agents={cfg.n_agents}` or pass maigdt.dataset_paths=[...]"
            )
    return paths


def _expert_paths(cfg: DictConfig, tasks: list[str]) -> list[Path]:
    st = cfg.maigdt
    if st.expert_paths:
        if len(st.expert_paths) != len(tasks):
            raise ValueError(
                f"maigdt.expert_paths has {len(st.expert_paths)} entries for "
                f"{len(tasks)} tasks {tasks}"
            )
        return [Path(p) for p in st.expert_paths]
    return [ensure_expert_dataset(_task_cfg(cfg, t), cfg.n_experts) for t in tasks]


def _dataset_scores(infos, tasks, envs, normalisers) -> dict[str, dict[str, float]]:
    """Per task, the mean episode return (and expert-normalised, per AUV) of its dataset(s): a file
    belongs to the task whose scenario its metadata names (the only task if it names none)."""
    by_name = {envs[t].scenario.name: t for t in tasks}
    groups: dict[str, list[torch.Tensor]] = {t: [] for t in tasks}
    for _path, meta, returns in infos:
        scen = meta.get("scenario")
        name = scen.get("name") if isinstance(scen, dict) else scen
        task = by_name.get(str(name)) if name is not None else None
        if task is None and len(tasks) == 1:
            task = tasks[0]
        if task is not None:
            groups[task].append(returns)
    out = {}
    for task, rets in groups.items():
        if not rets:
            continue
        r = torch.cat(rets).mean(0)  # [N]
        row = {"return": float(r.mean())}
        for i, v in enumerate(r.tolist()):
            row[f"return_agent{i}"] = v
        norm = normalisers.get(task)
        if norm is not None:
            row["normalised_return"] = float(norm(row["return"]))
            for i, v in enumerate(r.tolist()):
                row[f"normalised_return_agent{i}"] = float(norm(v))
        out[task] = row
    return out


def _check(cfg: DictConfig, st) -> None:
    """Refuse tasks and ``maigdt.rank_keep`` / ``rank_by`` settings that cannot go together,
    before any data is read."""
    tasks = [str(t) for t in (st.tasks or [cfg.scenario])]
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"maigdt.tasks lists a scenario twice: {tasks}")
    if not 0 < st.rank_keep <= 1:
        raise ValueError(f"maigdt.rank_keep must be in (0, 1], got {st.rank_keep}")
    if st.rank_by is None and st.rank_keep < 1:
        raise ValueError(
            f"maigdt.rank_keep={st.rank_keep} needs maigdt.rank_by=<a MADAC "
            "checkpoint> to rank with"
        )


def _select_episodes(td, infos, st, env, normalise_fn) -> tuple:
    """``td`` cut to the episodes that ``st.rank_by``'s discriminator ranks best, and a summary."""
    if st.rank_by is None:
        return td, None
    disc = discriminator_from_checkpoint(st.rank_by, env)
    scores = episode_scores(td, disc.reward)
    td, kept = keep_best_episodes(td, scores, st.rank_keep)
    # [episodes], the files' order = td's episode order
    returns = torch.cat([r for _, _, r in infos]).mean(-1)
    summary = {
        "by": str(st.rank_by),
        "keep": st.rank_keep,
        "kept": int(kept.sum()),
        "episodes": len(kept),
        "score_kept": float(scores[kept].mean()),
        "score_all": float(scores.mean()),
        "return_kept": float(returns[kept].mean()),
        "return_all": float(returns.mean()),
    }
    if normalise_fn is not None:
        summary["normalised_return_kept"] = float(normalise_fn(summary["return_kept"]))
        summary["normalised_return_all"] = float(normalise_fn(summary["return_all"]))
    print(
        f"kept {summary['kept']} of {summary['episodes']} episodes, ranked by the discriminator of "
        f"{st.rank_by}: mean score {summary['score_kept']:.2f} (all {summary['score_all']:.2f}); "
        f"mean return {summary['return_kept']:.1f} (all {summary['return_all']:.1f})"
    )
    return td, summary


def _budget_counts(td, infos, conditions) -> dict[str, int]:
    """What MAIGDT reads: the offline steps it trains on; expert episodes and steps: the
    conditioning trajectory of each task and any expert demonstration file among its data."""
    episodes = len(conditions)
    frames = sum(int(c.shape[0]) for c in conditions.values())
    for path, meta, returns in infos:
        if meta.get("kind") == "expert_demonstrations":
            episodes += len(returns)
            frames += int(dataset_info(path).n_steps)
    return {"dataset_frames": int(td.numel()), "expert_episodes": episodes, "expert_frames": frames}


def maigdt_data(cfg: DictConfig, st, env, ex: ExperimentConfig) -> TrainingData:
    """MAIGDT's data: the union of its tasks' datasets as slices of ``slice_len`` steps (episodes
    ranked, unsafe or perturbed steps dropped, mirrored, as its settings ask), each task's
    conditioning trajectory and normaliser, its validation per task, and its provenance."""
    algo: MAIGDTConfig = OmegaConf.to_object(st.algo)
    tasks = [str(t) for t in (st.tasks or [cfg.scenario])]
    data_paths = _dataset_paths(cfg, tasks)
    envs = {t: env_from_config(_task_cfg(cfg, t)) for t in tasks}  # sizes, checks, scenario names
    main = envs[tasks[0]]
    conditions, normalisers = {}, {}
    for task, path in zip(tasks, _expert_paths(cfg, tasks), strict=True):
        conditions[task], meta = conditioning_trajectory(
            path, envs[task], algo.condition_episode, algo.own_velocity
        )
        normalisers[task] = ReturnNormaliser.of(meta.get("normalisation"), cfg.reward)
    td, infos = read_offline_datasets(
        data_paths,
        algo,
        main.n_agents,
        main.obs_dim,
        unsafe_lead_s=st.unsafe_lead_s,
        d_safe=float(main.reward_cfg.d_safe),
    )
    scores = _dataset_scores(infos, tasks, envs, normalisers)  # of the files as they are
    td, selection = _select_episodes(td, infos, st, main, normalisers[tasks[0]])
    dropped = None
    if DROP_KEY in td.keys():
        # unsafe steps (maigdt.unsafe_lead_s) and perturbed ones (burst-noise files)
        td, dropped = drop_flagged_steps(td)
        dropped["unsafe_lead_s"] = st.unsafe_lead_s
        why = (
            "perturbed"
            if st.unsafe_lead_s is None
            else (
                f"perturbed, or within {st.unsafe_lead_s:g} s of an AUV inside d_safe "
                f"{main.reward_cfg.d_safe:g} m"
            )
        )
        print(
            f"not imitated: {dropped['steps'] - dropped['steps_kept']} of {dropped['steps']} steps "
            f"({why}), in {dropped['episodes_touched']} of {dropped['episodes']} episodes; "
            f"{dropped['runs']} runs remain"
        )
    budget_counts = _budget_counts(td, infos, conditions)
    if algo.mirror_augment:
        td = with_mirror_images(td)
    weights = slice_start_weights(td, algo.sampling, algo.slice_len)
    buffer = load_sequences(
        td.select("agents", "episode").exclude(("agents", "reward")),
        algo.slice_len,
        batch_size=ex.batch_size * algo.slice_len,
        start_weights=weights,
    )
    del td
    obs_stats = (
        observation_stats(buffer[: len(buffer)].get(OBS_KEY))
        if algo.obs_norm == "dataset"
        else None
    )
    names = {t: envs[t].scenario.name for t in tasks}
    metrics = {
        k: v
        for k, v in (("episode_selection", selection), ("dropped_steps", dropped))
        if v is not None
    }
    return TrainingData(
        learner_kwargs={"obs_stats": obs_stats, "conditions": conditions, "dataset_scores": scores},
        dataset=buffer,
        normalisers=normalisers,
        task_cfgs={t: _task_cfg(cfg, t) for t in tasks},
        env=main,
        extra={
            "tasks": tasks,
            "datasets": [str(p) for p in data_paths],
            "arch": algo.arch(main.n_agents, main.obs_dim),
            "condition": {names[t]: c.cpu() for t, c in conditions.items()},
        },
        budget_counts=budget_counts,
        upstream_budgets=[meta.get("budget") for _, meta, _ in infos],
        scenario_free=len(tasks) > 1,
        metrics=metrics,
    )


def _main_env(cfg: DictConfig, st):
    """The first task's env: what MAIGDT's sizes and checkpoints record (it collects no frame)."""
    return env_from_config(_task_cfg(cfg, str((st.tasks or [cfg.scenario])[0])))


train_maigdt = register_learner(
    "maigdt", MAIGDTStageConfig, data=maigdt_data, check=_check, env=_main_env, label="MAIGDT"
)
