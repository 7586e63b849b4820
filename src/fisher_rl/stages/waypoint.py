"""``stage=waypoint``: train the sim2sim expert's point-reaching policy with SAC (docs/references.md §4.1).

Writes into the run directory ``waypoint.pt`` (weights + the record needed to rebuild them),
``metrics.json`` and TorchRL CSV logs (``waypoint/scalars/*.csv``); with ``waypoint.ship=true``
also the shipped weights :data:`~fisher_rl.experts.waypoint_policy.SHIPPED_WEIGHTS` (or
``waypoint.ship_path``), which :func:`~fisher_rl.experts.waypoint_policy.load_waypoint_policy`
loads by default.  Config + ``seed`` reproduce a run.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import torch
from omegaconf import DictConfig, OmegaConf

from ..budget import Budget, new_part_id
from ..config import EnvConfig
from ..experts.waypoint_policy import (
    HELD_OUT_SEED,
    SHIPPED_WEIGHTS,
    WaypointTrainConfig,
    policy_meta,
    save_policy,
    tracking_errors,
    train_waypoint_policy,
)
from ..sim.dynamics import FossenParams
from ..utils.io import atomic_write_text
from .common import run_dir, training_stage
from .registry import register_stage

__all__ = ["WaypointStageConfig", "run_waypoint"]


@dataclass
class WaypointStageConfig:
    """``stage=waypoint``: SAC for the single-AUV point-reaching policy."""

    train: WaypointTrainConfig = field(default_factory=WaypointTrainConfig)
    eval_paths: int = 32  # held-out goal paths for the reported tracking error
    eval_seed: int = HELD_OUT_SEED
    ship: bool = False  # also write the weights to ship_path
    ship_path: Optional[str] = None  # noqa: UP045 (OmegaConf); default: src/fisher_rl/experts/weights/waypoint.pt
    progress: bool = True  # tqdm bar


@register_stage("waypoint", WaypointStageConfig)
@training_stage
def run_waypoint(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.waypoint
    if st.eval_paths < 1:
        raise ValueError(f"waypoint.eval_paths must be >= 1, got {st.eval_paths}")
    train_cfg: WaypointTrainConfig = OmegaConf.to_object(st.train)
    env_cfg: EnvConfig = OmegaConf.to_object(cfg.env)
    dynamics: FossenParams = OmegaConf.to_object(cfg.dynamics)
    if cfg.device != "cpu":
        print(f"stage=waypoint trains on the CPU (device={cfg.device!r} ignored)")
    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from torchrl.record.loggers.csv import CSVLogger

    logger = CSVLogger(exp_name="waypoint", log_dir=str(out))
    actor, metrics = train_waypoint_policy(
        train_cfg, seed=cfg.seed, env_cfg=env_cfg, dynamics=dynamics, logger=logger, progress=st.progress,
    )
    errs = tracking_errors(actor, st.eval_paths, st.eval_seed, task=train_cfg.task, env_cfg=env_cfg,
                           dynamics=dynamics)
    err, err_max = float(errs.mean()), float(errs.max())
    logger.log_scalar("heldout_tracking_error", err, step=metrics["frames"])
    meta = policy_meta(
        train_cfg, env_cfg, dynamics, cfg.seed, tracking_error=err, tracking_error_max=err_max,
        eval_paths=int(st.eval_paths), eval_seed=int(st.eval_seed), transient_s=5.0,
        val_tracking_error=metrics["val_tracking_error"], frames=metrics["frames"],
        updates=metrics["updates"], train_wall_s=round(metrics["wall_s"], 1),
    )
    weights = save_policy(out / "waypoint.pt", actor, meta)
    summary = {k: v for k, v in meta.items() if k not in ("train", "env", "dynamics", "obs_scale")}
    summary["budget"] = Budget().set_part(new_part_id("waypoint"), "waypoint", env_frames=int(metrics["frames"]),
                                          updates=int(metrics["updates"]), wall_s=round(metrics["wall_s"], 1),
                                          threads=torch.get_num_threads()).record()
    summary["weights"] = str(weights)
    if st.ship:
        shipped = save_policy(st.ship_path or SHIPPED_WEIGHTS, actor, meta)
        summary["shipped"] = str(shipped)
    atomic_write_text(out / "metrics.json", json.dumps({**summary, "history": metrics["history"]}, indent=2))
    print(f"waypoint policy: held-out tracking error {err:.3f} m (mean over {st.eval_paths} paths, "
          f"worst path {err_max:.3f} m), {metrics['frames']} frames, {metrics['updates']} updates, "
          f"{metrics['wall_s']:.0f} s")
    print(f"weights: {weights}" + (f"; shipped to {summary['shipped']}" if st.ship else ""))
    return summary
