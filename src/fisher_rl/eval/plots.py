"""Trajectory figures like the paper's Fig. 2 / Fig. 7."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from ..envs.render import draw_trajectories
from ..utils.io import atomic_path

__all__ = ["plot_rollout"]


def plot_rollout(env, td, path: Path, env_index: int = 0, title: str | None = None) -> Path:
    """Save the first episode of env ``env_index`` of a rollout as a PNG."""
    valid = td.get("valid")[env_index]
    auv = td.get(("next", "agents", "position"))[env_index][valid].cpu().numpy()
    tgt = td.get(("next", "target", "position"))[env_index][valid].cpu().numpy()
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    try:
        draw_trajectories(ax, tgt, auv, env.scenario.obstacles.cpu().numpy(), env.reward_cfg.d_safe,
                          title=title, path_xy=env.scenario.path.sample().cpu().numpy())
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)
