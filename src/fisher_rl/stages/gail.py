"""``stage=gail``: the GAIL + PPO baseline of FISHER stage 1 (ikostrikov's, centralised).

Reads the scenario's expert file (``stage.expert_path``, or the shared file that
:func:`~fisher_rl.stages.expert.ensure_expert_dataset` finds or makes, with ``n_experts``
episodes), trains :func:`~fisher_rl.algos.gail.train_gail` and writes into the run directory
``checkpoint.pt`` (periodic + final), ``metrics.json`` and TorchRL logs
(``gail/scalars/*.csv`` or TensorBoard).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..algos.common import make_logger
from ..algos.gail import GAILConfig, train_gail
from .common import (
    conditions_record,
    env_for_training,
    resume_checkpoint,
    run_dir,
    same_setting,
    training_stage,
    validation_for,
)
from .madac import load_experts
from .registry import register_stage

__all__ = ["GAILStageConfig", "run_gail"]


@dataclass
class GAILStageConfig:
    """``gail.*``: hyperparameters under ``algo``, data and resume paths beside them."""

    algo: GAILConfig = field(default_factory=GAILConfig)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a GAIL checkpoint.pt to continue from


@register_stage("gail", GAILStageConfig, algos=("gail",))
@training_stage
def run_gail(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.gail
    algo: GAILConfig = OmegaConf.to_object(st.algo)
    same_setting(cfg, "discriminator", algo.discriminator, "gail.algo.discriminator")
    resume = resume_checkpoint(cfg, run_dir(out_dir), st.resume, key="gail.resume")
    expert_td, _, norm, _ = load_experts(cfg, st.expert_path)
    env = env_for_training(cfg)
    validation = validation_for(cfg, {str(cfg.scenario): norm}, episodes=algo.eval_episodes, select=algo.select) \
        if algo.eval_interval else None
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logger = make_logger(out, "gail", algo.logger)
    _, metrics = train_gail(algo, env, expert_td, seed=cfg.seed, out_dir=out, n_experts=cfg.n_experts,
                            normalise=norm, validation=validation, logger=logger, resume=resume,
                            extra=conditions_record(cfg) or None)
    rate = metrics["updates_per_s"]
    print(f"GAIL+PPO: {metrics['episodes']} episodes, {metrics['frames']} frames, {metrics['iterations']} "
          f"iterations, {metrics['updates']} PPO updates ({'-' if rate is None else f'{rate:.1f}'} updates/s, "
          f"{metrics['frames_per_s']:.0f} frames/s overall) in {metrics['wall_s']:.1f} s; "
          f"checkpoint: {out / 'checkpoint.pt'}")
    return metrics
