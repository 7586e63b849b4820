"""``stage=expert``: sim2sim demonstrations for a scenario, written as one MCAP dataset.

Later stages call :func:`ensure_expert_dataset`, which finds the scenario's file in
``paths.data`` and generates it first when it is missing — under a file lock, so parallel
multirun jobs never build it twice or read it half-written.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from ..choices import Compression, DemoConditions
from ..data import DatasetError, dataset_info, read_dataset, write_dataset
from ..eval.tables import format_table
from ..experts.demos import EXPERT_VERSION
from ..experts.generate import expert_demonstrations, random_transitions
from ..experts.normalisation import ReturnNormaliser, normalisation_constants
from ..utils.io import json_safe
from ..utils.locks import file_lock
from .common import (
    config_dict,
    env_from_config,
    scenario_config_dict,
    scenario_metadata,
    suite_conditions,
    training_stage,
)
from .registry import register_stage

__all__ = [
    "ExpertStageConfig",
    "run_expert",
    "expert_dataset_path",
    "expert_world",
    "ensure_expert_dataset",
    "load_experts",
    "select_experts",
    "demo_conditions",
]


@dataclass
class ExpertStageConfig:
    """Disturbances that make the k demonstrations diverse, and where they go."""

    # own: the four disturbances below | suite: the validation suite's perturbation family instead
    # (layout scale and rotation included), the conditions policies are chosen and measured under
    conditions: DemoConditions = DemoConditions.own
    start_jitter: float = 1.0  # m, uniform on each start coordinate
    heading_jitter_deg: float = 5.0
    speed_jitter: float = 0.05  # relative target speed
    sensor_noise: float = 0.05  # m, m/s on the recorded relative states
    random_episodes: int = 8  # uniform-random episodes measured for return normalisation
    compression: Compression = Compression.zstd
    overwrite: bool = False
    path: str | None = None  # default: <paths.data>/experts_scenario<id>_n<N>-<world key>.mcap

    def __post_init__(self) -> None:
        self.compression = Compression.coerce(self.compression, "compression")
        self.conditions = DemoConditions.coerce(self.conditions, "expert.conditions")


def expert_world(cfg: DictConfig) -> dict:
    """Everything the demonstrations depend on: the scenario by its geometry, N, the env and
    dynamics settings, the expert seed and version, and the disturbances that diversify them.
    The shared file is named by its hash, so a run in another world never reads them."""
    st = _stage_defaults(cfg)
    disturbances = {
        k: getattr(st, k)
        for k in (
            "start_jitter",
            "heading_jitter_deg",
            "speed_jitter",
            "sensor_noise",
            "random_episodes",
        )
    }
    if str(st.conditions) == "suite":
        # recorded only when set, so the files of `own` keep their names
        disturbances = {
            "conditions": "suite",
            **demo_conditions(cfg),
            "random_episodes": st.random_episodes,
        }
    env = OmegaConf.to_container(cfg.env, resolve=True)
    # the file holds the constants of every reward setting
    env.get("reward", {}).pop("setting", None)
    return {
        "expert_version": EXPERT_VERSION,
        "scenario": str(cfg.scenario),
        "scenario_config": scenario_config_dict(cfg),
        "n_agents": int(cfg.n_agents),
        "env": env,
        "dynamics": OmegaConf.to_container(cfg.dynamics, resolve=True),
        "expert_seed": int(cfg.expert_seed),
        "disturbances": json_safe(disturbances),
    }


def expert_world_key(cfg: DictConfig) -> str:
    blob = json.dumps(json_safe(expert_world(cfg)), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:8]


def expert_dataset_path(cfg: DictConfig) -> Path:
    """``expert.path`` of ``stage=expert``, else the shared file of this world in ``paths.data``:
    ``experts_scenario<id>_n<N>-<world key>.mcap``."""
    st = _stage_defaults(cfg)
    if st.path:
        return Path(st.path)
    name = Path(str(cfg.scenario)).stem
    return (
        Path(cfg.paths.data)
        / f"experts_scenario{name}_n{cfg.n_agents}-{expert_world_key(cfg)}.mcap"
    )


def _stage_defaults(cfg: DictConfig):
    """``expert.*`` of the job (every stage that reads demonstrations mounts
    it), else the defaults."""
    return cfg.expert if "expert" in cfg and cfg.expert is not None else ExpertStageConfig()


def demo_conditions(cfg: DictConfig) -> dict[str, float]:
    """The env options the demonstrations are drawn under (``expert.conditions``)."""
    st = _stage_defaults(cfg)
    if str(st.conditions) == "suite":
        return suite_conditions(cfg)
    return {
        k: getattr(st, k)
        for k in ("start_jitter", "heading_jitter_deg", "speed_jitter", "sensor_noise")
    }


def generate_expert_dataset(
    cfg: DictConfig, n_episodes: int, path: Path, overwrite: bool = False
) -> dict:
    """Run ``n_episodes`` expert episodes as one batch and write them to ``path``.

    Seeded by ``cfg.expert_seed``, not the training seed: the file is shared by every job of a
    sweep, so its content must not depend on which job makes it (seeded by the training seed, the
    job of Table 2 that took the lock first would choose the demonstrations, and with them
    FISHER's result)."""
    if n_episodes < 1:
        raise ValueError(f"n_experts must be >= 1, got {n_episodes}")
    st = _stage_defaults(cfg)
    seed = int(cfg.expert_seed)
    env = env_from_config(cfg, num_envs=n_episodes, seed=seed, **demo_conditions(cfg))
    td, summary = expert_demonstrations(env)
    rnd_env = env_from_config(cfg, num_envs=max(1, st.random_episodes), seed=seed + 10_000)
    rnd = random_transitions(rnd_env, seed=seed)
    consts = normalisation_constants(td, rnd, env.scenario.obstacles, env.reward_cfg)
    meta = {
        "kind": "expert_demonstrations",
        "expert_version": EXPERT_VERSION,
        "scenario": scenario_metadata(env, cfg),
        "n_agents": env.n_agents,
        "dt": env.dt,
        "seed": seed,  # the expert seed
        "normalisation": consts,
        "indicators": {k: v for k, v in summary.items() if k not in ("returns", "agent_returns")},
        "returns": summary["returns"],
        "config": config_dict(cfg),
    }
    write_dataset(path, td, json_safe(meta), compression=st.compression, overwrite=overwrite)
    return meta


#: a shared expert file never holds fewer episodes, so the jobs of a sweep over
#: ``n_experts=1,5,10`` can all use the file whichever of them makes it
MIN_SHARED_EPISODES = 10


def ensure_expert_dataset(cfg: DictConfig, n_required: int) -> Path:
    """The scenario's expert file holding at least ``n_required`` episodes (made if missing)."""
    if n_required < 1:
        raise ValueError(f"n_experts must be >= 1, got {n_required}")
    geometry = scenario_config_dict(cfg)  # an unknown scenario fails here, before any lock file
    path = expert_dataset_path(cfg)
    with file_lock(path):
        if not path.exists():
            generate_expert_dataset(cfg, max(n_required, cfg.n_experts, MIN_SHARED_EPISODES), path)
    info = dataset_info(path)
    remake = f"python -m fisher_rl stage=expert scenario={cfg.scenario} n_agents={cfg.n_agents}"
    recorded = (info.metadata.get("scenario") or {}).get("config")
    if recorded is not None and recorded != geometry:
        raise DatasetError(
            f"{path}: recorded in another geometry of scenario {cfg.scenario} (obstacles "
            f"{[(o['center'], o['radius']) for o in recorded['obstacles']]}) than conf/scenarios "
            f"now gives; regenerate with `{remake} expert.overwrite=true` (or move it aside)"
        )
    made_with = int(info.metadata.get("seed", 0))  # older files: the seed of the job that made them
    if made_with != cfg.expert_seed:
        raise DatasetError(
            f"{path}: made with expert_seed={made_with}, but expert_seed={cfg.expert_seed} was "
            f"asked; regenerate with `{remake} expert_seed={cfg.expert_seed} "
            "expert.overwrite=true` (or move it aside)"
        )
    version = info.metadata.get("expert_version", 1)
    if version != EXPERT_VERSION:
        raise DatasetError(
            f"{path}: made by expert version {version}, but this code makes version "
            f"{EXPERT_VERSION} (experts/demos.py EXPERT_VERSION); regenerate with `{remake} "
            "expert.overwrite=true` (or move it aside)"
        )
    if info.n_episodes < n_required:
        raise DatasetError(
            f"{path}: holds {info.n_episodes} expert episodes but n_experts={n_required} were "
            f"requested; regenerate with `{remake} n_experts={n_required} expert.overwrite=true`"
        )
    return path


def load_experts(cfg: DictConfig, expert_path: str | None = None):
    """``(transitions, metadata, normaliser, path)`` of ``expert_path`` (a stage's own file), else
    of the run's shared expert file (made if missing); the normaliser is that of ``cfg.reward``."""
    path = expert_path or ensure_expert_dataset(cfg, cfg.n_experts)
    expert_td, meta = read_dataset(path, with_metadata=True)
    if meta.get("kind") != "expert_demonstrations":
        raise ValueError(f"{path}: not an expert dataset (kind={meta.get('kind')!r})")
    return expert_td, meta, ReturnNormaliser.of(meta.get("normalisation"), cfg.reward), path


def select_experts(
    td: TensorDictBase, n_agents: int, obs_dim: int, n_experts: int | None
) -> TensorDictBase:
    """The steps of the first ``n_experts`` episodes (by id; all for None) of flat expert
    transitions, refused with one line when their observations are not ``[n_agents, obs_dim]`` (an
    expert file of another N or observation layout)."""
    if n_experts is not None:
        if n_experts < 1:
            raise ValueError(f"n_experts must be >= 1, got {n_experts}")
        ep = td.get("episode").reshape(-1)
        ids = torch.unique(ep)
        if n_experts > len(ids):
            raise ValueError(
                f"{n_experts} expert episodes requested but the dataset holds {len(ids)}"
            )
        td = td[torch.isin(ep, ids[:n_experts])]
    shape = tuple(td.get(("agents", "observation")).shape[1:])
    if shape != (n_agents, obs_dim):
        raise ValueError(
            f"expert observations have shape {list(shape)} per step, the env's are "
            f"{[n_agents, obs_dim]}: the expert file is for another N or observation layout"
        )
    return td


@register_stage("expert", ExpertStageConfig, as_config=True)
@training_stage
def run_expert(cfg: DictConfig) -> dict:
    st = cfg.expert
    path = expert_dataset_path(cfg)
    if path.exists() and not st.overwrite:
        raise FileExistsError(f"{path} exists; pass expert.overwrite=true to replace it")
    with torch.no_grad(), file_lock(path):
        meta = generate_expert_dataset(cfg, cfg.n_experts, path, overwrite=st.overwrite)
    print(
        format_table(
            {k: tuple(v) for k, v in meta["indicators"].items()},
            f"expert demonstrations, scenario {meta['scenario']['name']}, N = {meta['n_agents']}, "
            f"{cfg.n_experts} episode(s)",
        )
    )
    print(f"dataset: {path}")
    return meta
