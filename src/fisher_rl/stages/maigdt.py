"""``stage=maigdt``: FISHER stage 2, offline MAIGDT on the stage-1 dataset(s), no reward function.

Reads the offline datasets ``maigdt.dataset_paths`` (default: one per task,
``<paths.data>/madac_scenario<id>_n<N>.mcap``, written by ``stage=dataset``), samples slices of
``2K - 1`` steps within episodes (:func:`~fisher_rl.data.load_sequences`) and trains
:func:`~fisher_rl.algos.maigdt.train_maigdt`.  ``maigdt.tasks`` (scenario ids, default
``[scenario]``) trains one model on the union of the tasks' datasets and evaluates it on each
task, conditioned on that task's expert trajectory (its expert file: ``maigdt.expert_paths`` or
:func:`~fisher_rl.stages.expert.ensure_expert_dataset`).  Writes ``checkpoint.pt``,
``metrics.json`` and TorchRL logs (``maigdt/scalars/...``) into the run directory.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from ..algos.common import make_logger
from ..algos.maigdt import (
    MAIGDTConfig,
    train_maigdt,
)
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
from ..algos.registry import checkpoint_provenance
from ..data import load_sequences
from ..experts.normalisation import normalise
from ..utils.io import atomic_write_text, json_safe
from ..utils.threads import restores_torch_threads
from .common import env_from_config, resume_checkpoint, run_dir, training_stage, validation_for
from .registry import register_stage

__all__ = ["MAIGDTStageConfig", "run_maigdt", "default_dataset_path"]


@dataclass
class MAIGDTStageConfig:
    """``stage=maigdt``: hyperparameters under ``algo``; tasks and data paths beside them."""

    algo: MAIGDTConfig = field(default_factory=MAIGDTConfig)
    tasks: list[str] | None = None  # scenario ids trained together (default: [scenario])
    dataset_paths: list[str] | None = None  # default: <paths.data>/madac_scenario<task>_n<N>.mcap per task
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
                f"{p}: no offline dataset for scenario {task}; make it with `python -m fisher_rl stage=dataset "
                f"dataset.checkpoint=<checkpoint.pt> scenario={task} n_agents={cfg.n_agents}` or pass maigdt.dataset_paths=[...]")
    return paths


def _expert_paths(cfg: DictConfig, tasks: list[str]) -> list[Path]:
    st = cfg.maigdt
    if st.expert_paths:
        if len(st.expert_paths) != len(tasks):
            raise ValueError(f"maigdt.expert_paths has {len(st.expert_paths)} entries for {len(tasks)} tasks {tasks}")
        return [Path(p) for p in st.expert_paths]
    from .expert import ensure_expert_dataset

    return [ensure_expert_dataset(_task_cfg(cfg, t), cfg.n_experts) for t in tasks]


def _normaliser(meta: dict, setting: str):
    consts = (meta.get("normalisation") or {}).get(setting)
    return None if consts is None else (lambda ret: normalise(ret, {setting: consts}, setting))


def _dataset_scores(infos, tasks, envs, normalisers) -> dict[str, dict[str, float]]:
    """Per task, the mean episode return (and expert-normalised, per AUV) of its dataset(s):
    a file belongs to the task whose scenario its metadata names (the only task if it names none)."""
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


def _check_rank_settings(st) -> None:
    """Refuse ``maigdt.rank_keep`` / ``rank_by`` settings that cannot go together, before any data is read."""
    if not 0 < st.rank_keep <= 1:
        raise ValueError(f"maigdt.rank_keep must be in (0, 1], got {st.rank_keep}")
    if st.rank_by is None and st.rank_keep < 1:
        raise ValueError(f"maigdt.rank_keep={st.rank_keep} needs maigdt.rank_by=<a MADAC checkpoint> to rank with")


def _select_episodes(td, infos, st, env, normalise_fn) -> tuple:
    """``td`` cut to the episodes that ``st.rank_by``'s discriminator ranks best, and a summary."""
    from ..algos.madac import discriminator_from_checkpoint

    if st.rank_by is None:
        return td, None
    disc = discriminator_from_checkpoint(st.rank_by, env)
    scores = episode_scores(td, disc.reward)
    td, kept = keep_best_episodes(td, scores, st.rank_keep)
    returns = torch.cat([r for _, _, r in infos]).mean(-1)  # [episodes], the files' order = td's episode order
    summary = {"by": str(st.rank_by), "keep": st.rank_keep, "kept": int(kept.sum()), "episodes": len(kept),
               "score_kept": float(scores[kept].mean()), "score_all": float(scores.mean()),
               "return_kept": float(returns[kept].mean()), "return_all": float(returns.mean())}
    if normalise_fn is not None:
        summary["normalised_return_kept"] = float(normalise_fn(summary["return_kept"]))
        summary["normalised_return_all"] = float(normalise_fn(summary["return_all"]))
    print(f"kept {summary['kept']} of {summary['episodes']} episodes, ranked by the discriminator of {st.rank_by}: "
          f"mean score {summary['score_kept']:.2f} (all {summary['score_all']:.2f}); mean return "
          f"{summary['return_kept']:.1f} (all {summary['return_all']:.1f})")
    return td, summary


def _budget_counts(td, infos, conditions) -> dict[str, int]:
    """What MAIGDT reads: the offline steps it trains on; expert episodes and steps: the
    conditioning trajectory of each task and any expert demonstration file among its data."""
    from ..data import dataset_info

    episodes = len(conditions)
    frames = sum(int(c.shape[0]) for c in conditions.values())
    for path, meta, returns in infos:
        if meta.get("kind") == "expert_demonstrations":
            episodes += len(returns)
            frames += int(dataset_info(path).n_steps)
    return {"dataset_frames": int(td.numel()), "expert_episodes": episodes, "expert_frames": frames}


@register_stage("maigdt", MAIGDTStageConfig, algos=("maigdt",))
@training_stage
@restores_torch_threads
def run_maigdt(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.maigdt
    algo: MAIGDTConfig = OmegaConf.to_object(st.algo)
    torch.set_num_threads(algo.num_threads)
    tasks = [str(t) for t in (st.tasks or [cfg.scenario])]
    if len(set(tasks)) != len(tasks):
        raise ValueError(f"maigdt.tasks lists a scenario twice: {tasks}")
    _check_rank_settings(st)
    resume = resume_checkpoint(cfg, run_dir(out_dir), st.resume, key="maigdt.resume")  # before reading or writing
    data_paths = _dataset_paths(cfg, tasks)
    envs = {t: env_from_config(_task_cfg(cfg, t)) for t in tasks}  # sizes, checks, scenario names
    main = envs[tasks[0]]
    conditions, normalisers = {}, {}
    for task, path in zip(tasks, _expert_paths(cfg, tasks), strict=True):
        conditions[task], meta = conditioning_trajectory(path, envs[task], algo.condition_episode, algo.own_velocity)
        normalisers[task] = _normaliser(meta, cfg.reward)
    td, infos = read_offline_datasets(data_paths, algo, main.n_agents, main.obs_dim, unsafe_lead_s=st.unsafe_lead_s,
                                      d_safe=float(main.reward_cfg.d_safe))
    scores = _dataset_scores(infos, tasks, envs, normalisers)  # of the files as they are
    td, selection = _select_episodes(td, infos, st, main, normalisers[tasks[0]])
    dropped = None
    if DROP_KEY in td.keys():  # unsafe steps (maigdt.unsafe_lead_s) and perturbed ones (burst-noise files)
        td, dropped = drop_flagged_steps(td)
        dropped["unsafe_lead_s"] = st.unsafe_lead_s
        why = "perturbed" if st.unsafe_lead_s is None else (
            f"perturbed, or within {st.unsafe_lead_s:g} s of an AUV inside d_safe {main.reward_cfg.d_safe:g} m")
        print(f"not imitated: {dropped['steps'] - dropped['steps_kept']} of {dropped['steps']} steps ({why}), "
              f"in {dropped['episodes_touched']} of {dropped['episodes']} episodes; {dropped['runs']} runs remain")
    budget_counts = _budget_counts(td, infos, conditions)
    if algo.mirror_augment:
        td = with_mirror_images(td)
    weights = slice_start_weights(td, algo.sampling, algo.slice_len)
    buffer = load_sequences(td.select("agents", "episode").exclude(("agents", "reward")), algo.slice_len,
                            batch_size=algo.batch_size * algo.slice_len, start_weights=weights)
    del td
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logger = make_logger(out, "maigdt", algo.logger)
    prov = checkpoint_provenance("maigdt", OmegaConf.to_container(st.algo, resolve=True), main, cfg.seed,
                                 tasks=tasks, datasets=[str(p) for p in data_paths])
    if len(tasks) > 1:  # loadable for each task's env (the loader checks its conditioning trajectory)
        prov.pop("scenario")
    validation = validation_for(cfg, normalisers, episodes=algo.eval_episodes, select=algo.select,
                                task_cfgs={t: _task_cfg(cfg, t) for t in tasks})
    agent, metrics = train_maigdt(algo, buffer, main.n_agents, main.obs_dim, main._act_low.cpu(),
                                  main._act_high.cpu(), conditions=conditions, validation=validation,
                                  dataset_scores=scores, seed=cfg.seed, out_dir=out, logger=logger,
                                  provenance=prov, resume=resume,
                                  budget_counts=budget_counts,
                                  upstream_budgets=[meta.get("budget") for _, meta, _ in infos], env=main)
    if selection is not None or dropped is not None:  # beside the training metrics, in the same file
        metrics.update({k: v for k, v in (("episode_selection", selection), ("dropped_steps", dropped))
                        if v is not None})
        atomic_write_text(out / "metrics.json", json.dumps(json_safe(metrics), indent=2))
    rate = metrics["sequences_per_s"]
    final = "; ".join(f"{t}: normalised return {metrics['final'][t].get('normalised_return', float('nan')):.3f} "
                      f"(dataset {scores.get(t, {}).get('normalised_return', float('nan')):.3f})" for t in tasks)
    print(f"MAIGDT: {metrics['updates']} updates ({'-' if rate is None else f'{rate:.0f}'} sequences/s) in "
          f"{metrics['wall_s']:.1f} s; {final}; checkpoint: {out / 'checkpoint.pt'}")
    return metrics
