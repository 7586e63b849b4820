"""The learners that train on the env and the demonstrations alone: ``stage=madac``, ``masac``,
``gail`` and ``bc``, each one config class registered on the one training stage
(:func:`~fisher_rl.stages.training.register_learner`).

* ``stage=madac``: FISHER stage 1, MADAC (``discriminator=decentralized``: MAIDAC) on the shared
  expert file (docs/madac.md); with ``madac.dataset.episodes > 0`` it ends by writing the offline
  dataset for stage 2 (:mod:`fisher_rl.stages.dataset`).
* ``stage=masac reward=cooperative|mixed|split``: the reward-engineering baseline, multi-agent SAC
  on the env reward of the root ``reward`` (the expert file only gives the normalisation).
* ``stage=gail``: GAIL + PPO, the on-policy imitation baseline.
* ``stage=bc``: behaviour cloning of the demonstrations, no env frames.
* ``stage=dagger``: DAgger, behaviour cloning on the learner's own states labelled online by the
  sim2sim expert (every label an expert query in its budget).

Every one writes ``checkpoint.pt``, ``policy.pt`` (with ``best_policy.pt`` / ``safe_policy.pt``),
``metrics.json`` and TorchRL logs (``<stage>/scalars``) into the run directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..algos.bc import BCConfig
from ..algos.dagger import DAggerConfig
from ..algos.gail import GAILConfig
from ..algos.madac import MADACConfig
from ..algos.masac import MASACConfig
from ..experts.demos import ExpertPolicy
from ..train.config import ExperimentConfig, experiment
from .common import same_setting
from .dataset import OfflineDatasetConfig, training_snapshots, write_offline_dataset
from .expert import load_experts
from .training import demonstration_data, register_learner

__all__ = [
    "MADACStageConfig",
    "MASACStageConfig",
    "GAILStageConfig",
    "BCStageConfig",
    "DAggerStageConfig",
]

#: the online learners' defaults: 200 episodes, a validation every 10 and a checkpoint every 50
_ONLINE = {"episodes": 200, "eval_interval": 10, "checkpoint_interval": 50}


@dataclass
class MADACStageConfig:
    """``madac.*``: MADAC / MAIDAC, its experiment, its demonstrations and
    the dataset it may write."""

    algo: MADACConfig = field(default_factory=MADACConfig)
    experiment: ExperimentConfig = experiment(**_ONLINE)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a checkpoint.pt to continue from (or top-level resume=true)
    dataset: OfflineDatasetConfig = field(default_factory=OfflineDatasetConfig)


@dataclass
class MASACStageConfig:
    """``masac.*``: MASAC on the env reward of the root ``reward``; its experiment."""

    algo: MASACConfig = field(default_factory=MASACConfig)
    experiment: ExperimentConfig = experiment(**_ONLINE)
    expert_path: str | None = None  # only for the normalisation constants
    resume: str | None = None


@dataclass
class GAILStageConfig:
    """``gail.*``: GAIL + PPO; its experiment (2048 frames per PPO iteration)."""

    algo: GAILConfig = field(default_factory=GAILConfig)
    experiment: ExperimentConfig = experiment(frames_per_batch=2048, **_ONLINE)
    expert_path: str | None = None
    resume: str | None = None


@dataclass
class BCStageConfig:
    """``bc.*``: behaviour cloning; its experiment (in updates: validated every
    250, kept at its best)."""

    algo: BCConfig = field(default_factory=BCConfig)
    experiment: ExperimentConfig = experiment(
        updates=20_000, eval_interval=250, patience=8, checkpoint_interval=1000
    )
    expert_path: str | None = None
    resume: str | None = None


def _one_discriminator(stage: str):
    """The check that ``<stage>.algo.discriminator`` is the root
    ``discriminator``'s (it reads it)."""

    def check(cfg: DictConfig, st) -> None:
        same_setting(cfg, "discriminator", st.algo.discriminator, f"{stage}.algo.discriminator")

    return check


@dataclass
class DAggerStageConfig:
    """``dagger.*``: DAgger; its experiment (the learner drives from the first frame; an evaluation
    every 8 episodes, patience 6 from 64 episodes on) and how the expert labels displaced AUVs."""

    algo: DAggerConfig = field(default_factory=DAggerConfig)
    experiment: ExperimentConfig = experiment(
        warmup_steps=0,
        utd=0.25,
        episodes=200,
        eval_interval=8,
        patience=6,
        min_delta=0.02,
        patience_after=64,
        checkpoint_interval=8,
    )
    expert_path: str | None = None
    resume: str | None = None
    # the expert re-plans from an AUV's own position once it is this far from its APF particle
    # (ExpertPolicy.reanchor_m; None: never, the expert exactly as it makes the demonstrations)
    expert_reanchor_m: float | None = None


def _dagger_data(cfg: DictConfig, st, env, ex):
    data = demonstration_data(cfg, st, env, DAggerConfig.associated_class(), ex)
    opts = {} if st.expert_reanchor_m is None else {"reanchor_m": float(st.expert_reanchor_m)}
    data.learner_kwargs["expert"] = ExpertPolicy.for_env(env, **opts)
    return data


def _madac_dataset(cfg: DictConfig, st, out: Path, metrics: dict) -> None:
    """With ``madac.dataset.episodes > 0``: the offline dataset of the kept
    policy and its snapshots."""
    ds: OfflineDatasetConfig = OmegaConf.to_object(st.dataset)
    if ds.episodes > 0:
        _, meta, _, _ = load_experts(cfg, st.expert_path)
        metrics["dataset"] = str(
            write_offline_dataset(
                cfg,
                out / "checkpoint.pt",
                ds,
                meta,
                out=out / "offline_dataset.mcap",
                overwrite=True,
                extra_checkpoints=training_snapshots(out, ds.snapshots),
            )
        )


def _masac_data(cfg: DictConfig, st, env, ex):
    data = demonstration_data(cfg, st, env, MASACConfig.associated_class(), ex)
    data.learner_kwargs["reward_setting"] = str(cfg.reward)
    data.extra.pop("reward")  # the learner records its own
    return data


train_madac = register_learner(
    "madac",
    MADACStageConfig,
    algos=("madac", "maidac"),
    check=_one_discriminator("madac"),
    finish=_madac_dataset,
    label="MADAC",
)
train_masac = register_learner("masac", MASACStageConfig, data=_masac_data, label="MASAC")
train_gail = register_learner(
    "gail", GAILStageConfig, check=_one_discriminator("gail"), label="GAIL+PPO"
)
train_bc = register_learner("bc", BCStageConfig, label="BC")
train_dagger = register_learner("dagger", DAggerStageConfig, data=_dagger_data, label="DAgger")
