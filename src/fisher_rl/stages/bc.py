"""``stage=bc``: behaviour cloning on the expert demonstrations (the imitation baseline).

Reads the shared expert file (``n_experts`` episodes, or ``bc.expert_path``), fits MADAC's actor
to its (observation, action) pairs (:mod:`fisher_rl.algos.bc`) and keeps the best policy on the
validation suite. It uses no env frames: its budget is the demonstrations. Writes
``checkpoint.pt``, ``policy.pt`` (and ``best_policy.pt`` / ``safe_policy.pt``), ``metrics.json``
and TorchRL logs (``bc/scalars``) into the run directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from ..algos.bc import BCConfig, train_bc
from ..algos.common import make_logger
from ..algos.madac import expert_for_env
from ..utils.threads import restores_torch_threads
from .common import env_from_config, resume_checkpoint, run_dir, training_stage, validation_for
from .madac import load_experts
from .registry import register_stage

__all__ = ["BCStageConfig", "run_bc"]


@dataclass
class BCStageConfig:
    """``bc.*``: hyperparameters and loop under ``algo``; the demonstrations and resume beside."""

    algo: BCConfig = field(default_factory=BCConfig)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a checkpoint.pt to continue from (or top-level resume=true)


@register_stage("bc", BCStageConfig, algos=("bc",))
@training_stage
@restores_torch_threads
def run_bc(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.bc
    algo: BCConfig = OmegaConf.to_object(st.algo)
    torch.set_num_threads(algo.num_threads)
    out = run_dir(out_dir)
    resume = resume_checkpoint(cfg, out, st.resume, key="bc.resume")
    expert_td, _, norm, expert_path = load_experts(cfg, st.expert_path)
    env = env_from_config(cfg)  # sizes, action bounds and the checkpoint's provenance: no frame is collected
    expert_td = expert_for_env(expert_td, env.n_agents, env.obs_dim, cfg.n_experts)
    validation = validation_for(cfg, {str(cfg.scenario): norm}, episodes=algo.eval_episodes, select=algo.select) \
        if algo.eval_interval else None
    out.mkdir(parents=True, exist_ok=True)
    _, metrics = train_bc(algo, env, expert_td, seed=cfg.seed, out_dir=out, validation=validation,
                          logger=make_logger(out, "bc", algo.logger), resume=resume,
                          extra={"expert_path": str(expert_path), "n_experts": cfg.n_experts})
    n_read = metrics["budget"]["total"]["expert_episodes"]
    best = (metrics.get("selection") or {}).get("score")
    print(f"BC: {metrics['updates']} updates in {metrics['wall_s']:.1f} s on {n_read} demonstrations "
          f"({int(expert_td.numel())} pairs); kept: validation {best if best is None else f'{best:.3f}'}; "
          f"checkpoint: {out / 'checkpoint.pt'}")
    return metrics
