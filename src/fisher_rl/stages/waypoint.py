"""``stage=waypoint``: train the sim2sim expert's point-reaching policy with SAC
(docs/references.md §4.1).

The point-reaching SAC (:mod:`fisher_rl.algos.waypoint_sac`) on the one training stage: its env is a
batched :class:`~fisher_rl.envs.waypoint.WaypointEnv` (``waypoint.task``, ``waypoint.num_envs``
envs, seeded by ``seed``), and its validation measures the tracking error on
``waypoint.validation_paths`` goal paths of
:data:`~fisher_rl.experts.waypoint_policy.VALIDATION_SEED` (lower is better; the run keeps its
best). After the run it writes into the run directory ``waypoint.pt`` (the kept weights + the record
needed to rebuild them, with the tracking error on ``waypoint.eval_paths`` held-out paths) beside
the trainer's ``checkpoint.pt``, ``policy.pt`` and ``metrics.json``; with ``waypoint.ship=true``
also the shipped weights :data:`~fisher_rl.experts.waypoint_policy.SHIPPED_WEIGHTS` (or
``waypoint.ship_path``), which :func:`~fisher_rl.experts.waypoint_policy.load_waypoint_policy` loads
by default. Config + ``seed`` reproduce a run.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

from omegaconf import DictConfig, OmegaConf

from ..algos.waypoint_sac import WaypointSACConfig
from ..config import EnvConfig
from ..envs.waypoint import OBS_DIM, WaypointConfig, WaypointEnv
from ..eval.validation import Validation
from ..experts.waypoint_policy import (
    HELD_OUT_SEED,
    SHIPPED_WEIGHTS,
    VALIDATION_SEED,
    evaluate_tracking,
    load_waypoint_policy,
    make_waypoint_actor,
    save_policy,
    tracking_errors,
)
from ..sim.dynamics import FossenParams
from ..train.config import ExperimentConfig, experiment
from ..utils.io import atomic_write_text, json_safe
from ..utils.torch_files import load_state
from .training import TrainingData, register_learner

__all__ = ["WaypointStageConfig", "TrackingValidation", "train_waypoint"]


@dataclass
class WaypointStageConfig:
    """``waypoint.*``: the point-reaching SAC, its experiment, its task and what it writes."""

    algo: WaypointSACConfig = field(default_factory=WaypointSACConfig)
    # 150,016 env frames (a multiple of 256), 256 per batch (8 steps of 32 envs), 10,240 random
    # frames, 64 updates per batch of 256 samples; a validation every 25 episodes (~10,000 frames)
    experiment: ExperimentConfig = experiment(
        total_frames=150_016,
        frames_per_batch=256,
        warmup_steps=10_240,
        utd=0.25,
        batch_size=256,
        buffer_size=300_032,
        eval_interval=25,
        checkpoint_interval=100,
    )
    task: WaypointConfig = field(default_factory=WaypointConfig)
    num_envs: int = 32
    validation_paths: int = 16  # goal paths of VALIDATION_SEED scored during training
    eval_paths: int = 32  # held-out goal paths for the reported tracking error
    eval_seed: int = HELD_OUT_SEED
    ship: bool = False  # also write the weights to ship_path
    ship_path: Optional[str] = None  # noqa: UP045 (OmegaConf); default: src/fisher_rl/experts/weights/waypoint.pt
    resume: Optional[str] = None  # noqa: UP045 (OmegaConf); a checkpoint.pt to continue from


class TrackingValidation(Validation):
    """Validation by tracking error: the mean AUV-goal distance on ``paths`` goal paths of
    :data:`VALIDATION_SEED` (the row's ``tracking_error``; its ``return``
    is minus it, the score)."""

    def __init__(
        self,
        paths: int,
        task: WaypointConfig,
        env_cfg: EnvConfig,
        dynamics: FossenParams,
        select: str = "best",
    ):
        suite = {
            "name": "waypoint_validation",
            "purpose": "validation",
            "episodes": int(paths),
            "seed": VALIDATION_SEED,
        }
        super().__init__({"waypoint": None}, {"waypoint": None}, suite, select)
        self.paths, self.task, self.env_cfg, self.dynamics = int(paths), task, env_cfg, dynamics

    def evaluate(self, policies) -> dict[str, dict]:
        err = evaluate_tracking(
            policies["waypoint"],
            self.paths,
            VALIDATION_SEED,
            task=self.task,
            env_cfg=self.env_cfg,
            dynamics=self.dynamics,
        )
        return {"waypoint": {"tracking_error": err, "return": -err}}


def _parts(cfg: DictConfig, st) -> tuple[WaypointConfig, EnvConfig, FossenParams]:
    return (
        OmegaConf.to_object(st.task),
        OmegaConf.to_object(cfg.env),
        OmegaConf.to_object(cfg.dynamics),
    )


def _env(cfg: DictConfig, st) -> WaypointEnv:
    for name in ("num_envs", "validation_paths", "eval_paths"):
        if not st[name] >= 1:
            raise ValueError(f"waypoint.{name} must be >= 1, got {st[name]}")
    if cfg.device != "cpu":
        print(f"stage=waypoint trains on the CPU (device={cfg.device!r} ignored)")
    task, env_cfg, dynamics = _parts(cfg, st)
    return WaypointEnv(
        num_envs=int(st.num_envs), cfg=task, env_cfg=env_cfg, dynamics=dynamics, seed=cfg.seed
    )


def _data(cfg: DictConfig, st, env, ex: ExperimentConfig) -> TrainingData:
    task, env_cfg, dynamics = _parts(cfg, st)
    return TrainingData(
        validation=TrackingValidation(st.validation_paths, task, env_cfg, dynamics, ex.select),
        extra={"task": asdict(task)},
    )


def _finish(cfg: DictConfig, st, out: Path, metrics: dict) -> None:
    """The kept actor's held-out tracking error, ``waypoint.pt`` and
    (``waypoint.ship``) the shipped weights."""
    algo: WaypointSACConfig = OmegaConf.to_object(st.algo)
    ex: ExperimentConfig = OmegaConf.to_object(st.experiment)
    task, env_cfg, dynamics = _parts(cfg, st)
    actor = make_waypoint_actor(env_cfg, algo.hidden, algo.obs_scale, algo.fine_gain)
    actor.load_state_dict(load_state(out / "policy.pt", what="policy file")["modules"]["actor"])
    errs = tracking_errors(
        actor, st.eval_paths, st.eval_seed, task=task, env_cfg=env_cfg, dynamics=dynamics
    )
    err, err_max = float(errs.mean()), float(errs.max())
    sel = metrics.get("selection") or {}
    meta = {
        "train": {**asdict(algo), **asdict(ex), "task": asdict(task), "num_envs": int(st.num_envs)},
        "env": asdict(env_cfg),
        "dynamics": asdict(dynamics),
        "seed": int(cfg.seed),
        "obs_scale": list(algo.obs_scale),
        "obs_dim": OBS_DIM,
        "tracking_error": err,
        "tracking_error_max": err_max,
        "eval_paths": int(st.eval_paths),
        "eval_seed": int(st.eval_seed),
        "transient_s": 5.0,
        "val_tracking_error": None if sel.get("score") is None else -float(sel["score"]),
        "frames": metrics["frames"],
        "updates": metrics["updates"],
        "train_wall_s": round(metrics["wall_s"], 1),
    }
    weights = save_policy(out / "waypoint.pt", actor, meta)
    metrics.update(tracking_error=err, tracking_error_max=err_max, weights=str(weights))
    if st.ship:
        metrics["shipped"] = str(save_policy(st.ship_path or SHIPPED_WEIGHTS, actor, meta))
    atomic_write_text(out / "metrics.json", json.dumps(json_safe(metrics), indent=2))
    load_waypoint_policy(weights)  # the file loads as the experts load it
    print(
        f"waypoint policy: held-out tracking error {err:.3f} m (mean over {st.eval_paths} paths, "
        f"worst path {err_max:.3f} m); weights: {weights}"
        + (f"; shipped to {metrics['shipped']}" if st.ship else "")
    )


train_waypoint = register_learner(
    "waypoint", WaypointStageConfig, data=_data, env=_env, finish=_finish, label="waypoint SAC"
)
