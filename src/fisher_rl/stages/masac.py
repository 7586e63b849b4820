"""``stage=masac reward=cooperative|mixed|split``: the reward-engineering baseline.

Multi-agent SAC (CTDE, one centralised critic head per AUV) on the env reward of the chosen
setting (:mod:`fisher_rl.algos.masac`). The expert file is only read for its normalisation
constants (made when missing, like every stage-1 run). Writes ``checkpoint.pt``,
``metrics.json`` and TorchRL logs (``masac/scalars``) into the run directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..algos.common import make_logger
from ..algos.masac import MASACConfig, train_masac
from .common import (
    conditions_record,
    env_for_training,
    resume_checkpoint,
    run_dir,
    training_stage,
    validation_for,
)
from .madac import load_experts
from .registry import register_stage

__all__ = ["MASACStageConfig", "run_masac"]


@dataclass
class MASACStageConfig:
    """``masac.*``: hyperparameters under ``algo``; the root ``reward`` is the setting it trains on."""

    algo: MASACConfig = field(default_factory=MASACConfig)
    expert_path: str | None = None  # only for the normalisation constants
    resume: str | None = None


@register_stage("masac", MASACStageConfig, algos=("masac",))
@training_stage
def run_masac(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.masac
    algo: MASACConfig = OmegaConf.to_object(st.algo)
    resume = resume_checkpoint(cfg, run_dir(out_dir), st.resume, key="masac.resume")
    _, _, norm, expert_path = load_experts(cfg, st.expert_path)
    env = env_for_training(cfg)
    validation = validation_for(cfg, {str(cfg.scenario): norm}, episodes=algo.eval_episodes, select=algo.select) \
        if algo.eval_interval else None
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _, metrics = train_masac(algo, env, seed=cfg.seed, out_dir=out, normalise=norm, validation=validation,
                             logger=make_logger(out, "masac", algo.logger), resume=resume,
                             extra={"expert_path": str(expert_path), **conditions_record(cfg)})
    rate = metrics["updates_per_s"]
    print(f"MASAC ({cfg.reward}): {metrics['episodes']} episodes, {metrics['frames']} frames, "
          f"{metrics['updates']} updates ({'-' if rate is None else f'{rate:.1f}'} updates/s) in "
          f"{metrics['wall_s']:.1f} s; checkpoint: {out / 'checkpoint.pt'}")
    return metrics
