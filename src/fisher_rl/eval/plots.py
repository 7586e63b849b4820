"""Trajectory figures like the paper's Fig. 2 / Fig. 7, and training curves with seed bands."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..envs.render import AUV_COLORS, draw_trajectories
from ..utils.io import atomic_path

__all__ = ["plot_rollout", "plot_trajectory_panels", "plot_curves", "plot_intervals"]


def _panel_size(xy: list[np.ndarray], width: float, pad: float = 6.0) -> tuple[float, float]:
    """(width, height) in inches of an equal-aspect panel that fits the points ``xy`` (each ``[..., 2]``)."""
    pts = np.concatenate([np.asarray(a, dtype=float).reshape(-1, 2) for a in xy if np.size(a)], 0)
    span = np.ptp(pts, axis=0) + 2 * pad
    aspect = float(span[1] / max(span[0], 1e-6))
    return width, float(np.clip(width * aspect, 0.35 * width, 1.6 * width)) + 0.6  # + the title


def _obstacle_points(obstacles) -> np.ndarray:
    ob = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    return np.concatenate([ob[:, :2] - ob[:, 2:], ob[:, :2] + ob[:, 2:]], 0) if len(ob) else np.zeros((0, 2))


def plot_rollout(env, td, path: Path, env_index: int = 0, title: str | None = None) -> Path:
    """Save the first episode of env ``env_index`` of a rollout as a PNG, sized to the trajectories."""
    valid = td.get("valid")[env_index]
    auv = td.get(("next", "agents", "position"))[env_index][valid].cpu().numpy()
    tgt = td.get(("next", "target", "position"))[env_index][valid].cpu().numpy()
    fig, ax = plt.subplots(figsize=_panel_size([auv, tgt, _obstacle_points(env.scenario.obstacles.cpu())], 8.0),
                           dpi=110)
    try:
        draw_trajectories(ax, tgt, auv, env.scenario.obstacles.cpu().numpy(), env.reward_cfg.d_safe,
                          title=title, path_xy=env.scenario.path.sample().cpu().numpy())
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def _save(fig, path: Path) -> Path:
    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def plot_trajectory_panels(panels: list[dict], path: Path, title: str | None = None) -> Path:
    """Fig. 7: one panel per method.  Each panel is a dict with ``title``, ``target_xy`` ``[T, 2]``,
    ``auv_xy`` ``[T, N, 2]``, ``obstacles`` ``[K, 3]``, ``d_safe`` and optionally ``path_xy``."""
    ncols = min(len(panels), 3)
    nrows = math.ceil(len(panels) / ncols)
    w, h = _panel_size([a for p in panels for a in (p["target_xy"], p["auv_xy"], _obstacle_points(p.get("obstacles", [])))],
                       5.5)
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows + (0.5 if title else 0)), dpi=100,
                             squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, p in zip(axes.flat, panels, strict=False):
        path_xy = p.get("path_xy")
        draw_trajectories(ax, np.asarray(p["target_xy"]), np.asarray(p["auv_xy"]),
                          np.asarray(p.get("obstacles", []), dtype=float).reshape(-1, 3), p.get("d_safe", 8.0),
                          title=p.get("title"), path_xy=None if path_xy is None else np.asarray(path_xy))
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_curves(series: dict[str, list[tuple[np.ndarray, np.ndarray]]], path: Path, xlabel: str,
                ylabel: str = "normalised return", title: str | None = None) -> Path:
    """One line per method: the mean over its runs (seeds) with a ± std band.

    ``series[method]`` is a list of ``(x, y)`` runs; they are interpolated onto the first run's
    x values inside the range every run covers."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for i, (method, runs) in enumerate(series.items()):
        col = AUV_COLORS[i % len(AUV_COLORS)]
        lo = max(float(np.min(x)) for x, _ in runs)
        hi = min(float(np.max(x)) for x, _ in runs)
        grid = np.asarray(runs[0][0], dtype=float)
        grid = grid[(grid >= lo) & (grid <= hi)]
        if grid.size == 0:
            continue
        ys = np.stack([np.interp(grid, np.asarray(x, dtype=float), np.asarray(y, dtype=float)) for x, y in runs])
        mean, std = ys.mean(0), ys.std(0)
        ax.plot(grid, mean, color=col, lw=1.6, label=f"{method} ({len(runs)} seed{'s' if len(runs) > 1 else ''})")
        ax.fill_between(grid, mean - std, mean + std, color=col, alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_intervals(cells: dict[str, dict[str, tuple[float, float, float] | None]], rows: list[tuple[str, str]],
                   path: Path, title: str | None = None) -> Path:
    """rliable-style interval plot: one panel per indicator (``rows``: ``(key, label)``), one line
    per method, the IQM as a tick and its 95 % interval as a bar."""
    methods = list(cells)
    ncols = min(len(rows), 4)
    nrows = math.ceil(len(rows) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 0.45 * len(methods) * nrows + 1.2 * nrows),
                             dpi=100, squeeze=False)
    for ax in axes.flat[len(rows):]:
        ax.set_visible(False)
    for ax, (key, label) in zip(axes.flat, rows, strict=False):
        drawn = 0
        for i, m in enumerate(methods):
            c = cells[m].get(key)
            if c is None or not all(np.isfinite(c)):
                continue
            col = AUV_COLORS[i % len(AUV_COLORS)]
            ax.barh(i, c[2] - c[1], left=c[1], height=0.6, color=col, alpha=0.5)
            ax.plot([c[0], c[0]], [i - 0.3, i + 0.3], color="k", lw=1.5)
            drawn += 1
        if not drawn:
            ax.text(0.5, 0.5, "no finite values\n(no obstacle)" if key == "min_obstacle_distance" else "no values",
                    ha="center", va="center", transform=ax.transAxes, fontsize=8, color="0.4")
            ax.set_xticks([])
        ax.margins(x=0.08)
        ax.set_yticks(range(len(methods)))
        ax.set_yticklabels(methods if ax in axes[:, 0] else [""] * len(methods), fontsize=8)
        ax.set_ylim(-0.6, len(methods) - 0.4)
        ax.invert_yaxis()
        ax.set_title(label, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(axis="x", labelsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)
