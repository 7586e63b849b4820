"""``stage=evaluate``: a trained policy (or the sim2sim experts) for E deterministic episodes.

``stage.policy`` is a ``checkpoint.pt`` (any algorithm :func:`~fisher_rl.algos.registry.load_policy`
knows; refused with one line when it was trained for another scenario, N or observation size)
or ``experts``.  The E episodes run as one batch (E envs in one :class:`TrackingEnv`).  Writes
into the run directory:

* ``evaluation.csv``: one row per episode (six indicators, lambda, return, terminated, length);
* ``evaluation.json``: the same rows, mean ± std of each, and the provenance (method, seeds,
  scenario, N, reward setting, checkpoint path) that ``stage=report`` groups by;
* ``evaluation.mcap``: the trajectories (TED transitions, :mod:`fisher_rl.data` format);
* ``trajectory.png`` (``stage.plot``): the first episode.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..config import register_stage_schema
from ..data import DatasetError, dataset_info, write_dataset
from ..envs.metrics import INDICATORS
from ..eval.evaluate import per_agent_returns
from ..eval.plots import plot_rollout
from ..eval.rollout import indicators_of_rollout, rollout_episodes, rollout_to_transitions
from ..eval.tables import format_table, summarize
from ..utils.io import atomic_write_text, json_safe
from .common import EXPERTS, config_dict, env_from_config, policy_for, run_dir, scenario_metadata

__all__ = ["EvaluateStageConfig", "run_evaluate", "method_name", "EVALUATION_COLUMNS", "EVALUATION_KIND"]

#: ``evaluation.json``'s ``kind`` (what ``stage=report`` looks for).
EVALUATION_KIND = "fisher_rl.evaluation"

#: per-episode columns of ``evaluation.csv`` (after ``episode``), in order.
EVALUATION_COLUMNS = (*INDICATORS, "algebraic_connectivity", "return", "terminated", "episode_length")


@dataclass
class EvaluateStageConfig:
    """``stage=evaluate stage.policy=<checkpoint.pt | experts>``."""

    name: str = "evaluate"
    policy: str = "experts"  # a checkpoint path, or "experts" (the sim2sim expert)
    episodes: int = 10  # E, run as one batch of E envs
    label: str | None = None  # method name in the report (default: from the checkpoint)
    eval_seed: int | None = None  # seed of the evaluation env (default: the root `seed`)
    plot: bool = True  # trajectory.png of the first episode
    foxglove_every: int = 10  # Foxglove scene stride in evaluation.mcap (0: none)
    compression: str = "zstd"


register_stage_schema("evaluate", EvaluateStageConfig)


def method_name(extra: dict) -> str:
    """The report's column name of a checkpoint: its algorithm, ``maidac`` for MADAC with a
    decentralised discriminator, ``masac_<reward setting>`` for MASAC."""
    algo = str(extra.get("algo"))
    config = extra.get("config") or {}
    if algo == "madac" and config.get("discriminator") == "decentralized":
        return "maidac"
    if algo == "masac":
        setting = extra.get("reward") or extra.get("reward_setting") or config.get("reward") \
            or config.get("reward_setting") or config.get("setting")
        if isinstance(setting, dict):  # a whole RewardConfig
            setting = setting.get("setting")
        return f"masac_{setting}" if setting else "masac"
    return algo


def _normalisation(cfg: DictConfig):
    """The expert file's return constants for ``cfg.reward`` when that file exists (else None)."""
    from .expert import expert_dataset_path

    path = expert_dataset_path(cfg)
    if not path.exists():
        return None
    try:
        consts = (dataset_info(path).metadata.get("normalisation") or {}).get(cfg.reward)
    except DatasetError:
        return None
    return consts


def _checkpoint_extra(path: Path) -> dict:
    """A checkpoint's ``extra`` without reading its replay buffer (memory-mapped load)."""
    from ..algos.registry import read_checkpoint

    return dict(read_checkpoint(path, mmap=True)["extra"])


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["episode", *columns])
    for r in rows:
        w.writerow([r["episode"], *(repr(float(r[c])) if c != "terminated" else int(r[c]) for c in columns)])
    return buf.getvalue()


def run_evaluate(cfg: DictConfig) -> dict:
    st = cfg.stage
    if st.episodes < 1:
        raise ValueError(f"stage.episodes must be >= 1, got {st.episodes}")
    if not st.policy:
        raise ValueError("stage=evaluate needs stage.policy=<checkpoint.pt> or stage.policy=experts")
    eval_seed = cfg.seed if st.eval_seed is None else int(st.eval_seed)
    env = env_from_config(cfg, num_envs=st.episodes, seed=eval_seed)
    if st.policy == EXPERTS:
        policy = policy_for(EXPERTS, env)
        method, algo, checkpoint, train_seed, extra = EXPERTS, EXPERTS, None, cfg.seed, {}
    else:
        path = Path(st.policy).expanduser().resolve()
        policy = policy_for(path, env)  # refuses a non-checkpoint, another scenario / N / observation size
        extra = _checkpoint_extra(path)
        algo, method, checkpoint = str(extra.get("algo")), method_name(extra), str(path)
        train_seed = extra.get("seed", cfg.seed)
    if st.label:
        method = str(st.label)

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = rollout_episodes(env, policy)
    ind = indicators_of_rollout(env, td)
    agent_ret = per_agent_returns(td)  # [E, N]
    for i in range(env.n_agents):
        ind[f"return_agent{i}"] = agent_ret[:, i]
    columns = [*EVALUATION_COLUMNS, *(f"return_agent{i}" for i in range(env.n_agents))]
    consts = _normalisation(cfg)
    if consts is not None:
        denom = consts["expert"] - consts["random"]
        ind["normalised_return"] = (ind["return"].double() - consts["random"]) / denom
        columns.append("normalised_return")
    rows = [{"episode": e, **{c: float(ind[c][e]) for c in columns}} for e in range(st.episodes)]
    summary = summarize({c: ind[c] for c in columns})

    out = run_dir()
    out.mkdir(parents=True, exist_ok=True)
    provenance = {
        "method": method, "algo": algo, "label": st.label, "policy": st.policy, "checkpoint": checkpoint,
        "seed": int(train_seed) if train_seed is not None else None, "eval_seed": eval_seed,
        "scenario": env.scenario.name, "n_agents": int(env.n_agents), "reward": str(cfg.reward),
        "obs_dim": int(env.obs_dim), "dt": float(env.dt), "d_safe": float(env.reward_cfg.d_safe),
        "n_episodes": int(st.episodes),
    }
    meta = {
        "kind": "evaluation",
        **provenance,
        "scenario": scenario_metadata(env, cfg),
        "target_path": [[round(x, 3), round(y, 3)] for x, y in env.scenario.path.sample(200).tolist()],
        "normalisation": consts,
        "checkpoint_extra": {k: v for k, v in extra.items() if k in ("algo", "seed", "scenario", "n_agents")},
        "config": config_dict(cfg),
    }
    mcap = write_dataset(out / "evaluation.mcap", rollout_to_transitions(td), json_safe(meta),
                         compression=st.compression, foxglove_every=st.foxglove_every, overwrite=True)
    report = json_safe({  # what is written (strict JSON: an infinite distance is null)
        "kind": EVALUATION_KIND,
        "version": 1,
        **provenance,
        "dataset": mcap.name,
        "columns": columns,
        "summary": {k: {"mean": m, "std": s} for k, (m, s) in summary.items()},
        "rows": rows,
        "config": config_dict(cfg),
    })
    atomic_write_text(out / "evaluation.csv", _csv_text(rows, columns))
    atomic_write_text(out / "evaluation.json", json.dumps(report, indent=2))
    title = (f"{method}, scenario {env.scenario.name}, N = {env.n_agents}, {st.episodes} episode(s), "
             f"reward = {cfg.reward} (mean ± std over episodes)")
    print(format_table(summary, title))
    if st.plot:
        plot_rollout(env, td, out / "trajectory.png", title=f"Scenario {env.scenario.name}: {method}")
    print(f"evaluation: {out / 'evaluation.json'}")
    return report
