"""``stage=export [path=<file.mcap>]``: an expert file or an offline dataset as a Minari dataset
and a D4RL-style ``.npz`` (:mod:`fisher_rl.data.export`). Without ``path``, the expert file of the
configured world (made if missing, as every stage that reads demonstrations does).

The Minari dataset's env spec is ``fisher_rl/Tracking-v0`` in the world the file was recorded in:
its scenario geometry, N, env and dynamics settings, and the reward setting its rewards are in;
``MinariDataset.recover_environment()`` builds that env. Minari writes only under
``export.minari_dir`` (default ``<run dir>/minari``), its ``MINARI_DATASETS_PATH`` for the export,
and nothing is downloaded.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path

import gymnasium
from omegaconf import DictConfig

from .. import __version__
from ..data import DatasetError, read_dataset
from ..data.export import episode_arrays, write_d4rl_npz, write_minari
from ..envs.gym_env import ENV_ID, register_gymnasium
from .common import run_dir
from .expert import ensure_expert_dataset
from .registry import register_stage

__all__ = ["ExportStageConfig", "run_export", "env_spec_of"]


@dataclass
class ExportStageConfig:
    dataset_id: str | None = None  # the Minari id; default fisher_rl/<file name>-v0
    minari_dir: str | None = None  # the local Minari root written to; default <run dir>/minari
    npz: str | None = None  # the D4RL-style file; default <run dir>/<file name>.npz
    overwrite: bool = False  # replace an existing Minari dataset or .npz


def _reward_setting(meta: dict) -> str:
    """The reward setting the file's rewards were recorded in."""
    setting = meta.get("reward") or (meta.get("config") or {}).get("reward")
    if setting is None:
        raise DatasetError(
            "the dataset's metadata names no reward setting (neither 'reward' nor "
            "'config.reward'); only files written by stage=expert or stage=dataset can be exported"
        )
    return str(setting)


def env_spec_of(meta: dict, n_agents: int):
    """The Gymnasium ``EnvSpec`` of ``fisher_rl/Tracking-v0`` in the world a dataset's metadata
    names."""
    register_gymnasium()
    config = meta.get("config") or {}
    scenario = meta.get("scenario") or {}
    kwargs: dict = {
        "scenario": scenario.get("config") or scenario.get("name") or config.get("scenario"),
        "n_agents": int(meta.get("n_agents", n_agents)),
        "reward": _reward_setting(meta),
    }
    env = dict(config.get("env") or {})
    reward = dict(env.pop("reward", None) or {})
    reward.pop("setting", None)
    kwargs.update(env)
    kwargs.update(reward)
    if config.get("dynamics"):
        kwargs["dynamics"] = dict(config["dynamics"])
    if kwargs["scenario"] is None:
        raise DatasetError("the dataset's metadata names no scenario")
    return dataclasses.replace(gymnasium.spec(ENV_ID), kwargs=kwargs)


@register_stage("export", ExportStageConfig)
def run_export(cfg: DictConfig, out_dir=None) -> dict:
    st = cfg.export
    source = Path(cfg.path) if cfg.path else ensure_expert_dataset(cfg, int(cfg.n_experts))
    td, meta = read_dataset(source, with_metadata=True)
    arrays = episode_arrays(td, str(source))
    n_agents = int(arrays["actions"].shape[1])
    spec = env_spec_of(meta, n_agents)
    out = run_dir(out_dir)
    stem = re.sub(r"[^A-Za-z0-9_]+", "_", source.name.removesuffix(".mcap"))
    dataset_id = st.dataset_id or f"fisher_rl/{stem}-v0"
    setting = spec.kwargs["reward"]
    consts = (meta.get("normalisation") or {}).get(setting)
    kind = meta.get("kind", "dataset")
    scenario = (meta.get("scenario") or {}).get("name") or spec.kwargs["scenario"]
    minari_dir = Path(st.minari_dir) if st.minari_dir else out / "minari"
    written = write_minari(
        dataset_id,
        arrays,
        spec,
        minari_dir,
        algorithm_name=str(meta.get("algo") or kind),
        description=f"fisher_rl {kind} of {source.name}: scenario {scenario}, N = {n_agents}, "
        f"reward {setting} (per step: the mean of the AUVs' rewards)",
        requirements=[f"fisher_rl=={__version__}"],
        ref_scores=None if consts is None else (float(consts["random"]), float(consts["expert"])),
        overwrite=bool(st.overwrite),
    )
    npz = write_d4rl_npz(
        Path(st.npz) if st.npz else out / f"{stem}.npz", arrays, overwrite=bool(st.overwrite)
    )
    print(
        f"minari:  {dataset_id} ({len(arrays['lengths'])} episodes, "
        f"{len(arrays['rewards'])} steps) in {written}"
    )
    load = f"import minari; minari.load_dataset('{dataset_id}')"
    print(f'         MINARI_DATASETS_PATH={minari_dir} python -c "{load}"')
    print(f"d4rl:    {npz}")
    return {
        "dataset_id": dataset_id,
        "minari_dir": str(minari_dir),
        "npz": str(npz),
        "episodes": int(len(arrays["lengths"])),
        "steps": int(len(arrays["rewards"])),
    }
