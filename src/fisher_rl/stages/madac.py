"""``stage=madac``: FISHER stage 1, imitation of the sim2sim experts with MADAC (or MAIDAC).

Reads the scenario's expert file (``madac.expert_path``, or the shared file that
:func:`~fisher_rl.stages.expert.ensure_expert_dataset` finds or makes, with ``n_experts``
episodes), trains :func:`~fisher_rl.algos.madac.train_madac` and writes into the run directory
``checkpoint.pt`` (periodic + final), ``metrics.json`` and TorchRL logs
(``madac/scalars/*.csv`` or TensorBoard). ``discriminator=decentralized`` gives MAIDAC. Its settings
are ``cfg.madac`` (alone and in the pipeline). With ``madac.dataset.episodes > 0`` it ends by writing the offline dataset for stage 2
(:mod:`fisher_rl.stages.dataset`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..algos.common import make_logger
from ..algos.madac import MADACConfig, train_madac
from ..data import read_dataset
from .common import (
    conditions_record,
    env_for_training,
    expert_normaliser,
    resume_checkpoint,
    run_dir,
    same_setting,
    training_stage,
    validation_for,
)
from .dataset import OfflineDatasetConfig, training_snapshots, write_offline_dataset
from .registry import register_stage

__all__ = ["MADACStageConfig", "run_madac", "load_experts"]


@dataclass
class MADACStageConfig:
    """``madac.*``: hyperparameters under ``algo``, data, resume and dataset options beside."""

    algo: MADACConfig = field(default_factory=MADACConfig)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a checkpoint.pt to continue from (or top-level resume=true)
    dataset: OfflineDatasetConfig = field(default_factory=OfflineDatasetConfig)


def load_experts(cfg: DictConfig, expert_path: str | None = None):
    """(expert transitions, metadata, normaliser) of ``expert_path`` (a stage's own), else of the
    run's shared expert file."""
    if expert_path:
        path = expert_path
    else:
        from .expert import ensure_expert_dataset

        path = ensure_expert_dataset(cfg, cfg.n_experts)
    expert_td, meta = read_dataset(path, with_metadata=True)
    if meta.get("kind") != "expert_demonstrations":
        raise ValueError(f"{path}: not an expert dataset (kind={meta.get('kind')!r})")
    return expert_td, meta, expert_normaliser(meta, cfg.reward), path


@register_stage("madac", MADACStageConfig, algos=("madac", "maidac"))
@training_stage
def run_madac(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.madac
    algo: MADACConfig = OmegaConf.to_object(st.algo)
    same_setting(cfg, "discriminator", algo.discriminator, "madac.algo.discriminator")
    resume = resume_checkpoint(cfg, run_dir(out_dir), st.resume, key="madac.resume")
    expert_td, meta, norm, expert_path = load_experts(cfg, st.expert_path)
    env = env_for_training(cfg)
    validation = validation_for(cfg, {str(cfg.scenario): norm}, episodes=algo.eval_episodes, select=algo.select) \
        if algo.eval_interval else None
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logger = make_logger(out, "madac", algo.logger)
    agent, metrics = train_madac(algo, env, expert_td, seed=cfg.seed, out_dir=out, n_experts=cfg.n_experts,
                                 normalise=norm, validation=validation, logger=logger, resume=resume,
                                 extra={"expert_path": str(expert_path), "reward": cfg.reward, **conditions_record(cfg)})
    mode = "MADAC" if algo.discriminator == "centralized" else "MAIDAC"
    rate = metrics["updates_per_s"]
    print(f"{mode}: {metrics['episodes']} episodes, {metrics['frames']} frames, {metrics['updates']} updates "
          f"({'-' if rate is None else f'{rate:.1f}'} updates/s) in {metrics['wall_s']:.1f} s; "
          f"checkpoint: {out / 'checkpoint.pt'}")
    ds: OfflineDatasetConfig = OmegaConf.to_object(st.dataset)
    if ds.episodes > 0:
        metrics["dataset"] = str(write_offline_dataset(cfg, out / "checkpoint.pt", ds, meta,
                                                       out=out / "offline_dataset.mcap", overwrite=True,
                                                       extra_checkpoints=training_snapshots(out, ds.snapshots)))
    return metrics
