"""What every stage needs: the environment from the config, the run directory, a logger line."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..config import EnvConfig
from ..envs.tracking import TrackingEnv
from ..envs.scenarios import build_scenario
from ..sim.dynamics import FossenParams

__all__ = ["env_from_config", "run_dir"]


def env_from_config(cfg: DictConfig, num_envs: int | None = None, seed: int | None = None) -> TrackingEnv:
    """The :class:`TrackingEnv` that ``cfg`` describes (``cfg.reward`` picks the setting)."""
    env_cfg: EnvConfig = OmegaConf.to_object(cfg.env)
    env_cfg.reward.setting = cfg.reward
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
