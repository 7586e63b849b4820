"""``stage=madac``: FISHER stage 1, imitation of the sim2sim experts with MADAC (or MAIDAC).

Reads the scenario's expert file (``stage.expert_path``, or the shared file that
:func:`~fisher_rl.stages.expert.ensure_expert_dataset` finds or makes, with ``n_experts``
episodes), trains :func:`~fisher_rl.algos.madac.train_madac` and writes into the run directory
``checkpoint.pt`` (periodic + final), ``metrics.json`` and TorchRL logs
(``madac/scalars/*.csv`` or TensorBoard). ``stage.algo.discriminator=decentralized`` gives
MAIDAC. Writing the trained policy's rollouts as the offline dataset is a later stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import DictConfig, OmegaConf

from ..algos.common import make_logger
from ..algos.madac import MADACConfig, train_madac
from ..config import register_stage_schema
from ..data import read_dataset
from ..experts.normalisation import normalise
from .common import env_from_config, run_dir

__all__ = ["MADACStageConfig", "run_madac"]


@dataclass
class MADACStageConfig:
    """``stage=madac``: hyperparameters under ``algo``, data and resume paths beside them."""

    name: str = "madac"
    algo: MADACConfig = field(default_factory=MADACConfig)
    expert_path: str | None = None  # default: the scenario's shared expert file (made if missing)
    resume: str | None = None  # a checkpoint.pt to continue from


register_stage_schema("madac", MADACStageConfig)


def run_madac(cfg: DictConfig) -> dict:
    st = cfg.stage
    algo: MADACConfig = OmegaConf.to_object(st.algo)
    if st.expert_path:
        path = st.expert_path
    else:
        from .expert import ensure_expert_dataset

        path = ensure_expert_dataset(cfg, cfg.n_experts)
    expert_td, meta = read_dataset(path, with_metadata=True)
    consts = (meta.get("normalisation") or {}).get(cfg.reward)
    norm = None if consts is None else (lambda ret: normalise(ret, {cfg.reward: consts}, cfg.reward))
    env = env_from_config(cfg)
    eval_env = env_from_config(cfg, num_envs=algo.eval_episodes, seed=cfg.seed + 1) if algo.eval_interval else None
    out = run_dir()
    out.mkdir(parents=True, exist_ok=True)
    logger = make_logger(out, "madac", algo.logger)
    agent, metrics = train_madac(algo, env, expert_td, seed=cfg.seed, out_dir=out, n_experts=cfg.n_experts,
                                 normalise=norm, eval_env=eval_env, logger=logger, resume=st.resume)
    mode = "MADAC" if algo.discriminator == "centralized" else "MAIDAC"
    rate = metrics["updates_per_s"]
    print(f"{mode}: {metrics['episodes']} episodes, {metrics['frames']} frames, {metrics['updates']} updates "
          f"({'-' if rate is None else f'{rate:.1f}'} updates/s) in {metrics['wall_s']:.1f} s; "
          f"checkpoint: {out / 'checkpoint.pt'}")
    return metrics
