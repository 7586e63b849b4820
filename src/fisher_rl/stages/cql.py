"""``stage=cql``: the CQL offline baseline of FISHER stage 2.

Trains :func:`~fisher_rl.algos.cql.train_cql` on the union of the offline datasets of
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

from ..algos.common import OBS_KEY, make_logger
from ..algos.cql import CQLConfig, dataset_returns, normaliser, offline_transitions, train_cql
from ..data import dataset_info, load_transitions, read_dataset
from ..utils.threads import restores_torch_threads
from .common import env_from_config, resume_checkpoint, run_dir, training_stage, validation_for
from .registry import register_stage

__all__ = ["CQLStageConfig", "run_cql", "default_dataset_path"]


@dataclass
class CQLStageConfig:
    """``cql.*``: hyperparameters under ``algo``, data, tasks and resume beside them."""

    algo: CQLConfig = field(default_factory=CQLConfig)
    # offline datasets (their union is trained on); default: each task's stage-1 dataset
    dataset_paths: list[str] | None = None
    tasks: list[str] | None = None  # scenario ids trained together and evaluated on; default: [scenario]
    resume: str | None = None  # a CQL checkpoint.pt to continue from


def default_dataset_path(cfg: DictConfig) -> Path:
    """``<paths.data>/madac_scenario<id>_n<N>.mcap``: the scenario's stage-1 dataset."""
    return Path(cfg.paths.data) / f"madac_scenario{Path(str(cfg.scenario)).stem}_n{cfg.n_agents}.mcap"


def _task_cfg(cfg: DictConfig, task: str) -> DictConfig:
    return OmegaConf.merge(cfg, {"scenario": str(task)})


def _datasets(cfg: DictConfig) -> list[tuple[str, Path]]:
    """``(task, path)`` of every dataset to train on."""
    st = cfg.cql
    tasks = [str(t) for t in st.tasks] if st.tasks else None
    paths = [Path(p) for p in st.dataset_paths] if st.dataset_paths else None
    if tasks is not None and paths is not None and len(tasks) != len(paths):
        raise ValueError(f"cql.dataset_paths has {len(paths)} entries but cql.tasks has {len(tasks)}: "
                         "give one dataset per task")
    if paths is None:
        out = []
        for task in tasks or [str(cfg.scenario)]:
            path = default_dataset_path(_task_cfg(cfg, task))
            if not path.exists():
                raise FileNotFoundError(
                    f"{path}: no offline dataset for scenario {task}; make it with `python -m fisher_rl "
                    f"stage=dataset dataset.checkpoint=<checkpoint.pt> scenario={task} n_agents={cfg.n_agents}` or pass cql.dataset_paths=[...]")
            out.append((task, path))
        return out
    return list(zip(tasks or [str(cfg.scenario)] * len(paths), paths, strict=True))


@register_stage("cql", CQLStageConfig, algos=("cql",))
@training_stage
@restores_torch_threads
def run_cql(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    from .expert import ensure_expert_dataset

    st = cfg.cql
    algo: CQLConfig = OmegaConf.to_object(st.algo)
    torch.set_num_threads(algo.num_threads)
    resume = resume_checkpoint(cfg, run_dir(out_dir), st.resume, key="cql.resume")  # before reading or writing
    datasets = _datasets(cfg)
    env = env_from_config(cfg)  # sizes, action bounds and the checkpoint's provenance
    tasks, rows, scores = {}, [], {}
    for task in dict.fromkeys(t for t, _ in datasets):
        tcfg = _task_cfg(cfg, task)
        meta = dataset_info(ensure_expert_dataset(tcfg, 1)).metadata
        norm = normaliser(meta.get("normalisation"), cfg.reward)
        tasks[task] = (tcfg, norm)
    for task, path in datasets:
        tenv = env_from_config(tasks[task][0])  # the task's obstacles and reward setting
        if dataset_info(path).metadata.get("action_label") == "clean":  # DART: s' follows another action
            raise ValueError(f"{path}: its actions are DART labels (action_label=clean), not the actions that "
                             f"produced the next states; CQL needs dynamics-consistent transitions")
        td = read_dataset(path)
        shape = tuple(td.get(OBS_KEY).shape[1:])
        if shape != (env.n_agents, env.obs_dim):
            raise ValueError(f"{path}: observations are {list(shape)} per step but the env's are "
                             f"{[env.n_agents, env.obs_dim]} (another N or observation layout)")
        tr = offline_transitions(td, tenv.reward_cfg, tenv.scenario.obstacles)
        ret = dataset_returns(tr, td.get("episode")).mean(0)  # [N], mean over episodes
        norm = tasks[task][1]
        s = scores.setdefault(task, {"return": [], "normalised_return": [], "steps": 0})
        s["return"].append(float(ret.mean()))
        s["steps"] += tr.shape[0]
        if norm is not None:
            s["normalised_return"].append(float(norm(float(ret.mean()))))
        rows.append(tr)
        print(f"cql: {path} ({task}): {tr.shape[0]} transitions, dataset return {float(ret.mean()):.1f}"
              + (f" (normalised {s['normalised_return'][-1]:.3f})" if norm is not None else ""))
    dataset_scores = {}
    for task, s in scores.items():  # a task's score: the mean over its datasets
        d = {"return": sum(s["return"]) / len(s["return"]), "steps": s["steps"]}
        if s["normalised_return"]:
            d["normalised_return"] = sum(s["normalised_return"]) / len(s["normalised_return"])
        dataset_scores[task] = d
    buffer = load_transitions(torch.cat(rows, 0) if len(rows) > 1 else rows[0], batch_size=algo.batch_size,
                              device=env.device)
    del rows
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logger = make_logger(out, "cql", algo.logger)
    extra = {"reward": cfg.reward, "dataset_paths": [str(p) for _, p in datasets]}
    validation = validation_for(cfg, {t: n for t, (_, n) in tasks.items()}, episodes=algo.eval_episodes,
                                select=algo.select, task_cfgs={t: c for t, (c, _) in tasks.items()})
    upstream = [dataset_info(p).metadata.get("budget") for _, p in datasets]
    budget_counts = {"dataset_frames": int(sum(s["steps"] for s in scores.values()))}
    agent, metrics = train_cql(algo, buffer, env, validation=validation, seed=cfg.seed, out_dir=out,
                               dataset_scores=dataset_scores, logger=logger, resume=resume,
                               extra=extra, budget_counts=budget_counts, upstream_budgets=upstream)
    rate = metrics["updates_per_s"]
    final = metrics["history"]["evaluations"][-1] if metrics["history"]["evaluations"] else {}
    finals = {t: final[t].get("normalised_return", final[t].get("return")) for t in tasks if t in final}
    print(f"CQL: {metrics['updates']} updates ({'-' if rate is None else f'{rate:.1f}'} updates/s) in "
          f"{metrics['wall_s']:.1f} s; final normalised return "
          + ", ".join(f"{t}: {v:.3f}" for t, v in finals.items() if v is not None) + f"; checkpoint: {out / 'checkpoint.pt'}")
    return metrics
