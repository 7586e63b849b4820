"""Matplotlib drawing of scenes: obstacles with their safety circle, the target's path,
the target and the AUVs.  Shared by ``env.render()`` and the trajectory plots."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

AUV_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
              "tab:olive", "tab:cyan")


def draw_obstacles(ax, obstacles, d_safe: float = 8.0) -> None:
    """Each obstacle as a grey disc with a dashed circle ``d_safe`` beyond its edge."""
    for x, y, r in np.asarray(obstacles).reshape(-1, 3):
        ax.add_patch(plt.Circle((x, y), r, color="0.55", zorder=1))
        ax.add_patch(plt.Circle((x, y), r + d_safe, fill=False, ls="--", color="0.3", lw=1.0, zorder=1))


def draw_trajectories(ax, target_xy, auv_xy, obstacles, d_safe: float = 8.0, title: str | None = None,
                      path_xy=None) -> None:
    """``target_xy`` ``[T, 2]``, ``auv_xy`` ``[T, N, 2]``: a Fig. 2-style plot."""
    draw_obstacles(ax, obstacles, d_safe)
    if path_xy is not None:
        ax.plot(path_xy[:, 0], path_xy[:, 1], color="0.7", ls=":", lw=1.0)
    ax.plot(target_xy[:, 0], target_xy[:, 1], color="crimson", lw=2.0, label="target")
    ax.plot(*target_xy[-1], marker="*", color="crimson", ms=12)
    for i in range(auv_xy.shape[1]):
        col = AUV_COLORS[i % len(AUV_COLORS)]
        ax.plot(auv_xy[:, i, 0], auv_xy[:, i, 1], color=col, lw=1.4, label=f"AUV {i + 1}")
        ax.plot(*auv_xy[0, i], marker="o", color=col, ms=5)
        ax.plot(*auv_xy[-1, i], marker="^", color=col, ms=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)


def render_state(env, env_index: int = 0, trail=None) -> np.ndarray:
    """An RGB array of the current state of ``env`` (a :class:`TrackingEnv`)."""
    fig, ax = plt.subplots(figsize=(6, 6), dpi=80)
    try:
        scen = env.scenario
        draw_obstacles(ax, scen.obstacles.cpu().numpy(), env.reward_cfg.d_safe)
        path = scen.path.sample().cpu().numpy()
        ax.plot(path[:, 0], path[:, 1], color="0.7", ls=":", lw=1.0)
        tgt = env._tgt[env_index].cpu().numpy()
        ax.plot(*tgt, marker="*", color="crimson", ms=14)
        ax.add_patch(plt.Circle(tgt, env.detection_radius, fill=False, color="crimson", alpha=0.3))
        eta = env._eta[env_index].cpu().numpy()
        for i, (x, y, psi) in enumerate(eta):
            col = AUV_COLORS[i % len(AUV_COLORS)]
            ax.arrow(x, y, 3 * np.cos(psi), 3 * np.sin(psi), width=0.6, color=col)
        if trail is not None:
            tr = np.asarray(trail)
            for i in range(tr.shape[1]):
                ax.plot(tr[:, i, 0], tr[:, i, 1], color=AUV_COLORS[i % len(AUV_COLORS)], lw=1)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_title(f"scenario {scen.name}, t = {float(env._steps[env_index]) * env.dt:.1f} s")
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)
