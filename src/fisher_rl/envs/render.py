"""Matplotlib drawing of scenes: obstacles with their safety circle, the target's path,
the target and the AUVs.  Shared by ``env.render()`` and the trajectory plots."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

AUV_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)

#: inches beside a scene's axes that its labels take (left + right: the y tick labels and label;
#: bottom + top: the x tick labels and label, the title): a figure of the scene's shape plus this
#: room is filled by its equal-aspect axes rather than by empty canvas
LABEL_ROOM = (0.95, 1.0)
#: the height / width a scene's axes may take: a scene beyond these shows more water on its
#: short side rather than becoming a thin strip or column
RATIO_BOUNDS = (0.2, 2.5)


def disc_corners(obstacles, grow: float = 0.0) -> np.ndarray:
    """``[2K, 2]``: the lower-left and upper-right corners of the box around each obstacle
    ``[K, 3]`` (x, y, r), its radius grown by ``grow`` (the ``d_safe`` circle drawn around it)."""
    ob = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    r = ob[:, 2:] + grow
    return np.concatenate([ob[:, :2] - r, ob[:, :2] + r], 0)


def scene_extent(parts, pad: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """The lower-left and upper-right corners (m) of the points in ``parts`` (arrays ``[..., 2]``),
    ``pad`` beyond them on every side (about the origin when there are none)."""
    pts = np.concatenate(
        [np.zeros((0, 2)), *(np.asarray(a, dtype=float).reshape(-1, 2) for a in parts)], 0
    )
    pts = pts[np.isfinite(pts).all(1)]
    if not len(pts):
        pts = np.zeros((1, 2))
    return pts.min(0) - pad, pts.max(0) + pad


def axes_size(lo, hi, area: float, width_bounds: tuple[float, float]) -> tuple[float, float]:
    """(width, height) in inches of equal-aspect axes that show the box ``lo``-``hi`` on about
    ``area`` square inches: the box's shape, its height / width clamped to :data:`RATIO_BOUNDS`
    and its width to ``width_bounds``. The area, not the width, stays the same from scene to
    scene, so a wide scene gets wide axes instead of a thin strip in a fixed-width figure."""
    span = np.maximum(np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float), 1e-6)
    ratio = float(np.clip(span[1] / span[0], *RATIO_BOUNDS))
    width = float(np.clip(math.sqrt(area / ratio), *width_bounds))
    return width, width * ratio


def show_extent(fig, axes, lo, hi, rect=(0.0, 0.0, 1.0, 1.0)) -> None:
    """Lay ``fig`` out and make each of ``axes`` show the box ``lo``-``hi`` at equal aspect on the
    whole of its cell: where a cell's shape is not the box's (a clamped ratio, labels wider than
    :data:`LABEL_ROOM`), the shown range grows about the box's centre to the cell's shape, rather
    than the axes shrinking inside the cell. Twice, since the new limits can change the tick
    labels and so the layout. ``rect`` is the part of the figure the axes are laid out in
    (``tight_layout``'s), leaving room for what stands outside them, such as a suptitle."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    centre, span = (lo + hi) / 2, np.maximum(hi - lo, 1e-6)
    for _ in range(2):
        fig.tight_layout(rect=rect)
        for ax in axes:
            box = ax.get_position(original=True).size * fig.get_size_inches()  # inches
            half = np.maximum(span, span[::-1] * np.array([box[0] / box[1], box[1] / box[0]])) / 2
            ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
            ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
            ax.set_aspect("equal", adjustable="box")


def draw_obstacles(ax, obstacles, d_safe: float = 8.0) -> None:
    """Each obstacle as a grey disc with a dashed circle ``d_safe`` beyond its edge."""
    for x, y, r in np.asarray(obstacles).reshape(-1, 3):
        ax.add_patch(plt.Circle((x, y), r, color="0.55", zorder=1))
        ax.add_patch(
            plt.Circle((x, y), r + d_safe, fill=False, ls="--", color="0.3", lw=1.0, zorder=1)
        )


def draw_trajectories(
    ax, target_xy, auv_xy, obstacles, d_safe: float = 8.0, title: str | None = None, path_xy=None
) -> None:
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
    """An RGB array of the current state of ``env`` (a :class:`TrackingEnv`).

    The image has the shape of the scenario (its obstacles with their ``d_safe`` circles, and its
    path with the target's detection circle around every point of it), so every frame of an
    episode is the same size and shows the same place; the view grows only where the AUVs or their
    trail leave it."""
    scen = env.scenario
    obstacles, d_safe = scen.obstacles.cpu().numpy(), env.reward_cfg.d_safe
    path = scen.path.sample().cpu().numpy()
    static = [
        disc_corners(np.concatenate([path, np.full((len(path), 1), env.detection_radius)], 1)),
        disc_corners(obstacles, d_safe),
    ]
    tgt = env._tgt[env_index].cpu().numpy()
    eta = env._eta[env_index].cpu().numpy()
    lo, hi = scene_extent(
        [
            *static,
            eta[:, :2],
            disc_corners([[*tgt, env.detection_radius]]),
            *([] if trail is None else [trail]),
        ]
    )
    w, h = axes_size(*scene_extent(static), area=25.0, width_bounds=(3.5, 9.0))
    fig, ax = plt.subplots(figsize=(w + LABEL_ROOM[0], h + LABEL_ROOM[1]), dpi=80)
    try:
        draw_obstacles(ax, obstacles, d_safe)
        ax.plot(path[:, 0], path[:, 1], color="0.7", ls=":", lw=1.0)
        ax.plot(*tgt, marker="*", color="crimson", ms=14)
        ax.add_patch(plt.Circle(tgt, env.detection_radius, fill=False, color="crimson", alpha=0.3))
        for i, (x, y, psi) in enumerate(eta):
            col = AUV_COLORS[i % len(AUV_COLORS)]
            ax.arrow(x, y, 3 * np.cos(psi), 3 * np.sin(psi), width=0.6, color=col)
        if trail is not None:
            tr = np.asarray(trail)
            for i in range(tr.shape[1]):
                ax.plot(tr[:, i, 0], tr[:, i, 1], color=AUV_COLORS[i % len(AUV_COLORS)], lw=1)
        ax.grid(alpha=0.3)
        ax.set_title(f"scenario {scen.name}, t = {float(env._steps[env_index]) * env.dt:.1f} s")
        show_extent(fig, [ax], lo, hi)
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)
