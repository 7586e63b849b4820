"""What every stage needs: the environment from the config, the run directory, a logger line."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..config import EnvConfig
from ..envs.scenarios import build_scenario
from ..envs.tracking import TrackingEnv
from ..sim.dynamics import FossenParams

__all__ = ["env_from_config", "run_dir", "scenario_metadata", "config_dict"]


def env_from_config(cfg: DictConfig, num_envs: int | None = None, seed: int | None = None,
                    **env_overrides) -> TrackingEnv:
    """The :class:`TrackingEnv` that ``cfg`` describes (``cfg.reward`` picks the setting);
    ``env_overrides`` replace fields of ``cfg.env`` (e.g. the experts' disturbances)."""
    env_cfg: EnvConfig = OmegaConf.to_object(cfg.env)
    env_cfg.reward.setting = cfg.reward
    for k, v in env_overrides.items():
        if not hasattr(env_cfg, k):
            raise ValueError(f"unknown env option {k!r}")
        setattr(env_cfg, k, v)
    dyn: FossenParams = OmegaConf.to_object(cfg.dynamics)
    scen = build_scenario(cfg.scenario, cfg.n_agents, env_cfg.dt)
    return TrackingEnv(
        scen, n_agents=cfg.n_agents, num_envs=num_envs or cfg.num_envs, cfg=env_cfg,
        dynamics=dyn, seed=cfg.seed if seed is None else seed, device=cfg.device,
    )


def run_dir() -> Path:
    """Hydra's output directory for this job (the cwd when not run under Hydra)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except Exception:  # not under Hydra (tests, notebooks)
        return Path.cwd()


def scenario_metadata(env: TrackingEnv, cfg: DictConfig) -> dict:
    """What a dataset must carry about the world it was recorded in."""
    from ..envs.scenarios import load_scenario_config

    return {
        "name": env.scenario.name,
        "obstacles": env.scenario.obstacles.cpu().tolist(),
        "config": OmegaConf.to_container(OmegaConf.structured(load_scenario_config(cfg.scenario))),
    }


def config_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)
