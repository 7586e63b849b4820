"""``python -m fisher_rl stage=<name> scenario=<id> ...`` (Hydra; ``-m`` for sweeps)."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from .config import CONF_DIR, register_configs
from .stages import STAGES  # importing the stages stores their schemas

register_configs()


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base=None)
def main(cfg: DictConfig):
    name = cfg.stage.name
    if name not in STAGES:
        raise SystemExit(f"unknown stage {name!r}; available: {', '.join(sorted(STAGES))}")
    try:
        return STAGES[name](cfg)
    except (ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
