"""``stage=evaluate``: a trained policy (or a reference) on the episodes of an evaluation suite.

``evaluate.policy`` is a ``checkpoint.pt`` or ``policy.pt`` (any algorithm
:func:`~fisher_rl.algos.registry.load_policy` knows; refused with one line when it was trained for
another scenario, N or observation size, or when it holds anything but tensors and plain data),
``experts`` (the sim2sim expert) or ``pursuit`` (the hand-written pursuit policy on privileged world
state). ``evaluate.suite`` (default ``test``) names the suite (``conf/suites``): its episodes run as
one batch, deterministic actions. Writes into the run directory:

* ``evaluation.csv``: one row per episode (six indicators, lambda, return, terminated, length);
* ``evaluation.json``: the same rows, mean ± std of each, the suite, the policy's budget and
  provenance (method, seeds, scenario, N, reward setting, config hash, commits, dates);
* ``evaluation.mcap``: the trajectories (TED transitions, :mod:`fisher_rl.data` format);
* ``trajectory.png`` (``evaluate.plot``): the first episode.
* an animated GIF of the first episode (``evaluate.gif``: a ``.gif`` path, or ``true`` for
  ``episode.gif`` in the run directory; off by default).

With ``evaluate.registry=results/<experiment>`` the evaluation also goes into the results registry
(:mod:`fisher_rl.eval.results`), with the policy file beside it.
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

from ..algos.registry import read_checkpoint
from ..budget import Budget, uses_expert_queries
from ..choices import Compression
from ..data import DatasetError, dataset_info, write_dataset
from ..envs.metrics import INDICATORS
from ..envs.scenarios import build_scenario
from ..eval.evaluate import per_agent_returns
from ..eval.evaluations import EVALUATION_KIND
from ..eval.plots import gif_path, plot_rollout, save_episode_gif
from ..eval.results import TRAJECTORY_STRIDE, file_sha256, publish
from ..eval.rollout import indicators_of_rollout, rollout_episodes, rollout_to_transitions
from ..eval.suites import load_suite
from ..eval.tables import format_table, summarize
from ..experts.normalisation import ReturnNormaliser
from ..experts.pursuit import PursuitPolicy
from ..utils.io import atomic_write_text, json_safe
from ..utils.provenance import code_commit, utc_now
from .common import (
    EXPERTS,
    config_dict,
    policy_for,
    run_dir,
    scenario_metadata,
    scenario_of,
    suite_env,
)
from .expert import ensure_expert_dataset
from .registry import register_stage

__all__ = [
    "EvaluateStageConfig",
    "run_evaluate",
    "method_name",
    "EVALUATION_COLUMNS",
    "EVALUATION_KIND",
    "EVALUATION_VERSION",
    "PURSUIT",
    "REFERENCES",
]

#: 2: evaluations on a suite, with budget and provenance (version 1: the unperturbed env, no suite)
EVALUATION_VERSION = 2

#: the policy source that stands for the hand-written pursuit policy (privileged world state)
PURSUIT = "pursuit"
#: the policies that are references, not learners (no training seed, no budget)
REFERENCES = (EXPERTS, PURSUIT)

#: per-episode columns of ``evaluation.csv`` (after ``episode``), in order.
EVALUATION_COLUMNS = (
    *INDICATORS,
    "algebraic_connectivity",
    "return",
    "terminated",
    "episode_length",
)


@dataclass
class EvaluateStageConfig:
    """``stage=evaluate evaluate.policy=<checkpoint.pt | policy.pt | experts | pursuit>``
    ``evaluate.suite=<suite>``."""

    policy: str = "experts"  # a checkpoint or policy file, "experts" or "pursuit"
    suite: str = "test"  # conf/suites/<name>.yaml (or a suite YAML path)
    episodes: int | None = None  # None: the suite's
    label: str | None = None  # method name in the report (default: from the checkpoint)
    # results/<experiment>: also publish the evaluation there (eval/results.py)
    registry: str | None = None
    run: str | None = None  # the entry's run folder in the registry (default: <method>_seed<k>)
    # the registry's policy.pt of this run may be replaced (its run was made again)
    replace_policy: bool = False
    plot: bool = True  # trajectory.png of the first episode
    # an animated GIF of the first episode: a .gif path, or true for episode.gif in the run dir;
    # off by default: its hundred-odd frames take about half a minute to draw
    gif: str | None = None
    foxglove_every: int = 10  # Foxglove scene stride in evaluation.mcap (0: none)
    compression: Compression = Compression.zstd

    def __post_init__(self) -> None:
        self.compression = Compression.coerce(self.compression, "compression")


def method_name(extra: dict) -> str:
    """The report's column name of a checkpoint: its algorithm, ``maidac`` for MADAC with a
    decentralised discriminator, ``masac_<reward setting>`` for MASAC; ``_safe`` after it for a
    policy kept by the safe selection rule (``safe_policy.pt``)."""
    base = _algo_name(extra)
    return f"{base}_safe" if (extra.get("selection") or {}).get("rule") == "safe" else base


def _algo_name(extra: dict) -> str:
    algo = str(extra.get("algo"))
    config = extra.get("config") or {}
    if algo == "madac" and config.get("discriminator") == "decentralized":
        return "maidac"
    if algo == "masac":
        setting = (
            extra.get("reward")
            or extra.get("reward_setting")
            or config.get("reward")
            or config.get("reward_setting")
            or config.get("setting")
        )
        if isinstance(setting, dict):  # a whole RewardConfig
            setting = setting.get("setting")
        return f"masac_{setting}" if setting else "masac"
    return algo


def _normalisation(cfg: DictConfig):
    """The expert file's return constants for ``cfg.reward`` (the shared file, made if missing:
    the constants training normalised with)."""
    try:
        path = ensure_expert_dataset(cfg, 1)
        return (dataset_info(path).metadata.get("normalisation") or {}).get(cfg.reward)
    except DatasetError:
        return None


def _checkpoint_extra(path: Path) -> dict:
    """A checkpoint's ``extra`` without reading its replay buffer (memory-mapped load)."""
    return dict(read_checkpoint(path, mmap=True)["extra"])


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["episode", *columns])
    for r in rows:
        w.writerow(
            [
                r["episode"],
                *(repr(float(r[c])) if c != "terminated" else int(r[c]) for c in columns),
            ]
        )
    return buf.getvalue()


def _first_trajectory(env, td) -> dict:
    """The first episode, every :data:`TRAJECTORY_STRIDE`-th step (what a registry entry draws)."""
    valid = td.get("valid")[0]
    auv = td.get(("next", "agents", "position"))[0][valid][::TRAJECTORY_STRIDE]
    tgt = td.get(("next", "target", "position"))[0][valid][::TRAJECTORY_STRIDE]
    return {
        "stride": TRAJECTORY_STRIDE,
        "dt": float(env.dt),
        "target": tgt.round(decimals=2).tolist(),
        "auvs": auv.round(decimals=2).tolist(),
        "obstacles": env.scenario.obstacles.cpu().tolist(),
        "d_safe": float(env.reward_cfg.d_safe),
        "path": env.scenario.path.sample(200).round(decimals=2).tolist(),
    }


def _gif_target(value, out: Path) -> Path | None:
    """Where ``evaluate.gif`` asks for the GIF: None when off (null or false), ``episode.gif`` in
    the run directory for true (which the schema's string field holds as ``"True"``), else the path,
    checked before the episodes run."""
    text = "" if value is None else str(value).strip()
    if text.lower() in ("", "false", "none", "null"):
        return None
    return gif_path(out / "episode.gif" if text.lower() == "true" else text)


def _first_headings(td) -> list:
    """The first episode's AUV headings (rad) ``[T, N]`` at the rows of
    :func:`_first_trajectory`."""
    valid = td.get("valid")[0]
    return (
        td.get(("next", "agents", "heading"))[0][valid][::TRAJECTORY_STRIDE, :, 0]
        .round(decimals=3)
        .tolist()
    )


def _policy(st, env, cfg):
    """(policy, provenance fields, checkpoint extra, file path) of ``evaluate.policy``."""
    if st.policy == EXPERTS:
        return (
            policy_for(EXPERTS, env),
            {"method": EXPERTS, "algo": EXPERTS, "seed": None},
            {},
            None,
        )
    if st.policy == PURSUIT:
        return (
            PursuitPolicy.for_env(env),
            {"method": PURSUIT, "algo": PURSUIT, "seed": None},
            {},
            None,
        )
    path = Path(st.policy).expanduser().resolve()
    # refuses a non-checkpoint, another scenario / N / observation size
    policy = policy_for(path, env)
    extra = _checkpoint_extra(path)
    return (
        policy,
        {"method": method_name(extra), "algo": str(extra.get("algo")), "seed": extra.get("seed")},
        extra,
        path,
    )


@register_stage("evaluate", EvaluateStageConfig)
def run_evaluate(cfg: DictConfig, out_dir: Path | None = None) -> dict:
    st = cfg.evaluate
    if st.episodes is not None and st.episodes < 1:
        raise ValueError(f"evaluate.episodes must be >= 1 or null (the suite's), got {st.episodes}")
    if not st.policy:
        raise ValueError(
            "stage=evaluate needs evaluate.policy=<checkpoint.pt | policy.pt>, experts or pursuit"
        )
    gif = _gif_target(st.get("gif"), run_dir(out_dir))
    scen_name = build_scenario(scenario_of(cfg), cfg.n_agents, float(cfg.env.dt)).name
    suite = load_suite(st.suite, scen_name)
    env = suite_env(cfg, suite, st.episodes)
    episodes = env.num_envs
    policy, who, extra, path = _policy(st, env, cfg)
    method = str(st.label) if st.label else who["method"]

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = rollout_episodes(env, policy)
    ind = indicators_of_rollout(env, td)
    agent_ret = per_agent_returns(td)  # [E, N]
    for i in range(env.n_agents):
        ind[f"return_agent{i}"] = agent_ret[:, i]
    columns = [*EVALUATION_COLUMNS, *(f"return_agent{i}" for i in range(env.n_agents))]
    consts = _normalisation(cfg)
    normalise = ReturnNormaliser.of({cfg.reward: consts}, cfg.reward)
    if normalise is not None:
        ind["normalised_return"] = normalise(ind["return"].double())
        columns.append("normalised_return")
    rows = [{"episode": e, **{c: float(ind[c][e]) for c in columns}} for e in range(episodes)]
    summary = summarize({c: ind[c] for c in columns})

    out = run_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    budget = extra.get("budget") or Budget().record()
    provenance = {
        "method": method,
        "algo": who["algo"],
        "label": st.label,
        "policy": st.policy,
        "checkpoint": None if path is None else str(path),
        "seed": None if who["seed"] is None else int(who["seed"]),
        "scenario": env.scenario.name,
        "n_agents": int(env.n_agents),
        "reward": str(cfg.reward),
        "obs_dim": int(env.obs_dim),
        "dt": float(env.dt),
        "d_safe": float(env.reward_cfg.d_safe),
        "n_episodes": int(episodes),
        "suite": {**suite.record(), "episodes": int(episodes)},
    }
    record = {
        "budget": budget,
        "online_expert_queries": uses_expert_queries(budget),
        "config_hash": extra.get("config_hash"),
        "train_commit": extra.get("git_commit"),
        "trained_utc": extra.get("created_utc"),
        "selection": extra.get("selection"),
        "policy_sha256": None if path is None else file_sha256(path),
        "git_commit": code_commit(),
        "evaluated_utc": utc_now(),
    }
    meta = {
        "kind": "evaluation",
        **provenance,
        "scenario": scenario_metadata(env, cfg),
        "target_path": [
            [round(x, 3), round(y, 3)] for x, y in env.scenario.path.sample(200).tolist()
        ],
        "normalisation": consts,
        "checkpoint_extra": {
            k: v for k, v in extra.items() if k in ("algo", "seed", "scenario", "n_agents")
        },
        "config": config_dict(cfg),
    }
    mcap = write_dataset(
        out / "evaluation.mcap",
        rollout_to_transitions(td),
        json_safe(meta),
        compression=st.compression,
        foxglove_every=st.foxglove_every,
        overwrite=True,
    )
    report = json_safe(
        {  # what is written (strict JSON: an infinite distance is null)
            "kind": EVALUATION_KIND,
            "version": EVALUATION_VERSION,
            **provenance,
            **record,
            "normalisation": consts,
            "dataset": mcap.name,
            "columns": columns,
            "summary": {k: {"mean": m, "std": s} for k, (m, s) in summary.items()},
            "rows": rows,
            "trajectory": _first_trajectory(env, td),
            "validation_curve": extra.get("validation_curve") or [],
            "config": config_dict(cfg),
        }
    )
    atomic_write_text(out / "evaluation.csv", _csv_text(rows, columns))
    atomic_write_text(out / "evaluation.json", json.dumps(report, indent=2))
    title = (
        f"{method}, scenario {env.scenario.name}, N = {env.n_agents}, suite {suite.name} "
        f"({episodes} episodes), reward = {cfg.reward} (mean ± std over episodes)"
    )
    print(format_table(summary, title))
    if st.plot:
        plot_rollout(
            env, td, out / "trajectory.png", title=f"Scenario {env.scenario.name}: {method}"
        )
    if gif is not None:
        episode = {**report["trajectory"], "headings": _first_headings(td)}
        save_episode_gif(episode, gif, title=f"Scenario {env.scenario.name}: {method}")
        print(f"episode GIF: {gif}")
    print(f"evaluation: {out / 'evaluation.json'}")
    if st.registry:
        entry = publish(
            st.registry,
            {k: v for k, v in report.items() if k not in ("dataset", "config")},
            path,
            run=st.run,
            replace_policy=bool(st.replace_policy),
        )
        print(f"registry entry: {entry}")
    return report
