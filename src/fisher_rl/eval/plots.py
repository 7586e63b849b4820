"""Trajectory figures like the paper's Fig. 2 / Fig. 7, and training curves with seed bands."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.markers import MarkerStyle
from matplotlib.path import Path as MplPath
from matplotlib.transforms import Affine2D
from PIL import Image

from ..envs.render import (
    AUV_COLORS,
    LABEL_ROOM,
    axes_size,
    disc_corners,
    draw_trajectories,
    scene_extent,
    show_extent,
)
from ..utils.io import atomic_path

__all__ = [
    "plot_rollout",
    "plot_trajectory_panels",
    "plot_curves",
    "plot_intervals",
    "gif_path",
    "save_episode_gif",
]


def _panel_size(xy: list[np.ndarray], width: float, pad: float = 6.0) -> tuple[float, float]:
    """(width, height) in inches of an equal-aspect panel that fits the points
    ``xy`` (each ``[..., 2]``)."""
    pts = np.concatenate([np.asarray(a, dtype=float).reshape(-1, 2) for a in xy if np.size(a)], 0)
    span = np.ptp(pts, axis=0) + 2 * pad
    aspect = float(span[1] / max(span[0], 1e-6))
    return width, float(np.clip(width * aspect, 0.35 * width, 1.6 * width)) + 0.6  # + the title


def _obstacle_points(obstacles) -> np.ndarray:
    ob = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    return (
        np.concatenate([ob[:, :2] - ob[:, 2:], ob[:, :2] + ob[:, 2:]], 0)
        if len(ob)
        else np.zeros((0, 2))
    )


def plot_rollout(env, td, path: Path, env_index: int = 0, title: str | None = None) -> Path:
    """Save the first episode of env ``env_index`` of a rollout as a PNG,
    sized to the trajectories."""
    valid = td.get("valid")[env_index]
    panel = {
        "target_xy": td.get(("next", "target", "position"))[env_index][valid].cpu().numpy(),
        "auv_xy": td.get(("next", "agents", "position"))[env_index][valid].cpu().numpy(),
        "obstacles": env.scenario.obstacles.cpu().numpy(),
        "d_safe": env.reward_cfg.d_safe,
        "path_xy": env.scenario.path.sample().cpu().numpy(),
        "title": title,
    }
    return _save(_trajectory_figure([panel], area=30.0, width_bounds=(4.0, 12.0), dpi=110), path)


#: inches between the axes of neighbouring trajectory panels (across; down, where the title of
#: the panel below goes): the tick labels and axis labels stand only on the outer panels
_PANEL_GAP = (0.3, 0.5)


def _trajectory_figure(
    panels: list[dict],
    title: str | None = None,
    *,
    area: float = 20.0,
    width_bounds: tuple[float, float] = (3.0, 9.0),
    dpi: int = 100,
):
    """The laid-out figure of :func:`plot_trajectory_panels`. Every panel shows one box:
    everything any panel draws (tracks, the target's path, each obstacle with its ``d_safe``
    circle) and 6 m around it, so the methods compare at one scale and share the outer panels'
    tick labels. Each panel's axes take that box's shape on about ``area`` square inches
    (:func:`~fisher_rl.envs.render.axes_size`), and the figure is as large as its panels and
    labels, so the axes fill it: a wide scenario makes wide panels, not thin strips in a tall
    figure. Of 1 to 3 columns, the one whose figure is nearest 4:3 is taken, so wide panels
    stack and tall ones stand side by side."""
    parts = []
    for p in panels:
        parts += [
            p["target_xy"],
            p["auv_xy"],
            disc_corners(p.get("obstacles", []), float(p.get("d_safe", 8.0))),
        ]
        if p.get("path_xy") is not None:
            parts.append(p["path_xy"])
    lo, hi = scene_extent(parts)
    w, h = axes_size(lo, hi, area, width_bounds)

    def size(ncols: int) -> tuple[float, float]:
        nrows = math.ceil(len(panels) / ncols)
        return (
            ncols * w + (ncols - 1) * _PANEL_GAP[0] + LABEL_ROOM[0],
            nrows * h + (nrows - 1) * _PANEL_GAP[1] + LABEL_ROOM[1] + (0.4 if title else 0.0),
        )

    ncols = min(
        range(1, min(len(panels), 3) + 1),
        key=lambda c: abs(math.log(size(c)[1] / size(c)[0] / 0.75)),
    )
    nrows = math.ceil(len(panels) / ncols)
    ncols = math.ceil(len(panels) / nrows)  # rows as even as they can be
    fig, axes = plt.subplots(nrows, ncols, figsize=size(ncols), dpi=dpi, squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for i, (ax, p) in enumerate(zip(axes.flat, panels, strict=False)):
        path_xy = p.get("path_xy")
        draw_trajectories(
            ax,
            np.asarray(p["target_xy"]),
            np.asarray(p["auv_xy"]),
            np.asarray(p.get("obstacles", []), dtype=float).reshape(-1, 3),
            p.get("d_safe", 8.0),
            title=p.get("title"),
            path_xy=None if path_xy is None else np.asarray(path_xy),
        )
        if i + ncols < len(panels):  # a panel below shows the same x ticks
            ax.tick_params(labelbottom=False)
            ax.set_xlabel("")
        if i % ncols:
            ax.tick_params(labelleft=False)
            ax.set_ylabel("")
    if title:
        fig.suptitle(title)
    show_extent(fig, axes.flat[: len(panels)], lo, hi, rect=_layout_rect(fig))
    return fig


#: inches between a suptitle's lower edge and the highest axes title below it
_SUPTITLE_GAP = 0.15


def _layout_rect(fig) -> tuple[float, float, float, float]:
    """The part of ``fig`` that ``tight_layout`` lays its axes out in: all of it, or with a
    suptitle all but :data:`_SUPTITLE_GAP` at the top. ``tight_layout`` leaves the suptitle's
    band itself but no gap below it, so the top row's titles touch it."""
    title = fig._suptitle  # the Text of fig.suptitle(...), None without one
    if title is None or not title.get_text():
        return (0.0, 0.0, 1.0, 1.0)
    return (0.0, 0.0, 1.0, 1.0 - _SUPTITLE_GAP / fig.get_size_inches()[1])


def _save(fig, path: Path) -> Path:
    try:
        fig.tight_layout(rect=_layout_rect(fig))
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def plot_trajectory_panels(panels: list[dict], path: Path, title: str | None = None) -> Path:
    """Fig. 7: one panel per method.  Each panel is a dict with ``title``, ``target_xy`` ``[T, 2]``,
    ``auv_xy`` ``[T, N, 2]``, ``obstacles`` ``[K, 3]``, ``d_safe`` and optionally ``path_xy``.
    The figure is sized to the data (:func:`_trajectory_figure`)."""
    return _save(_trajectory_figure(panels, title), path)


def plot_curves(
    series: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    path: Path,
    xlabel: str,
    ylabel: str = "normalised return",
    title: str | None = None,
) -> Path:
    """One line per method: the mean over its runs (seeds) with a ± std band.

    ``series[method]`` is a list of ``(x, y)`` runs; they are interpolated onto the first run's
    x values inside the range every run covers (a run's repeated x values count once, their
    last y). A method with one point left is drawn as a marker; one with none or no finite
    value gets no legend entry, and the y range is that of what is drawn."""
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    drawn = 0
    for i, (method, runs) in enumerate(series.items()):
        col = AUV_COLORS[i % len(AUV_COLORS)]
        runs = [_increasing(x, y) for x, y in runs]
        runs = [(x, y) for x, y in runs if x.size]
        if not runs:
            continue
        lo = max(float(np.min(x)) for x, _ in runs)
        hi = min(float(np.max(x)) for x, _ in runs)
        grid = runs[0][0][(runs[0][0] >= lo) & (runs[0][0] <= hi)]
        if grid.size == 0:
            continue
        ys = np.stack([np.interp(grid, x, y) for x, y in runs])
        mean, std = ys.mean(0), ys.std(0)
        label = f"{method} ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
        ax.plot(grid, mean, color=col, lw=1.6, marker="o" if grid.size == 1 else None, label=label)
        ax.fill_between(grid, mean - std, mean + std, color=col, alpha=0.2, lw=0)
        drawn += 1
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(
            0.5,
            0.5,
            "no curve with finite values",
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=9,
            color="0.4",
        )
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


def _increasing(x, y) -> tuple[np.ndarray, np.ndarray]:
    """A run's finite points in increasing x, one per x value (the last one), as ``np.interp``
    needs them."""
    x, y = np.asarray(x, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    last = np.ones(x.size, dtype=bool)
    last[:-1] = x[1:] != x[:-1]
    return x[last], y[last]


def plot_intervals(
    cells: dict[str, dict[str, tuple[float, float, float] | None]],
    rows: list[tuple[str, str]],
    path: Path,
    title: str | None = None,
) -> Path:
    """rliable-style interval plot: one panel per indicator (``rows``: ``(key, label)``), one line
    per method, the IQM as a tick and its 95 % interval as a bar."""
    methods = list(cells)
    ncols = min(len(rows), 4)
    nrows = math.ceil(len(rows) / ncols)
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(3.4 * ncols, 0.45 * len(methods) * nrows + 1.2 * nrows),
        dpi=100,
        squeeze=False,
    )
    for ax in axes.flat[len(rows) :]:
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
            ax.text(
                0.5,
                0.5,
                "no finite values\n(no obstacle)"
                if key == "min_obstacle_distance"
                else "no values",
                ha="center",
                va="center",
                transform=ax.transAxes,
                fontsize=8,
                color="0.4",
            )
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


# --------------------------------------------------------------------------- episode animation
class _GifWriter(PillowWriter):
    """A :class:`PillowWriter` that names the format, since the atomic temporary name has no
    ``.gif`` suffix for Pillow to go by, and gives every frame the last frame's palette: the last
    frame holds every colour of the episode, so one palette without dithering keeps the colours
    steady from frame to frame and the file small."""

    colors = 64

    def finish(self):
        if not self._frames:  # the drawing failed before the first frame: nothing to write
            return
        pal = self._frames[-1].convert("RGB").quantize(colors=self.colors, dither=Image.Dither.NONE)
        frames = [
            f.convert("RGB").quantize(palette=pal, dither=Image.Dither.NONE) for f in self._frames
        ]
        frames[0].save(
            self.outfile,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=int(round(1000 / self.fps)),
            loop=0,
        )


def gif_path(path) -> Path:
    """``path`` as :func:`save_episode_gif` accepts it: a ``.gif`` name whose folder exists or can
    be made; anything else is a one-line :class:`ValueError` naming it, so that a typo fails before
    an evaluation runs rather than after."""
    p = Path(path).expanduser()
    if p.suffix.lower() != ".gif":
        raise ValueError(f"GIF path {p} must end in .gif")
    if p.is_dir():
        raise ValueError(f"GIF path {p} is a directory")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(
            f"cannot create the folder of GIF path {p}: {err.strerror or err}"
        ) from None
    return p


def _headings(auv: np.ndarray) -> np.ndarray:
    """``[T, N]`` direction of motion of ``auv`` ``[T, N, 2]``: the stand-in for recorded headings
    (evaluation.json's trajectory holds positions only)."""
    if len(auv) < 2:
        return np.zeros(auv.shape[:2])
    d = np.gradient(auv, axis=0)
    return np.arctan2(d[..., 1], d[..., 0])


#: an arrowhead pointing along +y: each AUV's marker, turned to its heading
_DART = MplPath(
    [(0.0, 1.0), (-0.6, -0.8), (0.0, -0.35), (0.6, -0.8), (0.0, 1.0)],
    [MplPath.MOVETO, MplPath.LINETO, MplPath.LINETO, MplPath.LINETO, MplPath.CLOSEPOLY],
)


def _fit_height(fig, ax, aspect: float) -> None:
    """Make ``fig`` as tall as its equal-aspect axes need at the width they get, ``aspect`` (data
    height / width, within :func:`_panel_size`'s bounds) being the data's: the axis labels take part
    of the width :func:`_panel_size` sizes from, which leaves empty bands above and below."""
    aspect = float(np.clip(aspect, 0.35, 1.6))
    for _ in range(3):  # the layout's margins change a little with the height
        fig.tight_layout()
        box = ax.get_position(original=True)
        w, h = fig.get_size_inches()
        fig.set_size_inches(w, h - box.height * h + box.width * w * aspect)
    fig.tight_layout()


def save_episode_gif(
    trajectory: dict,
    path,
    *,
    frames: int = 150,
    fps: int = 12,
    width: float = 5.0,
    dpi: int = 80,
    title: str | None = None,
    pad: float = 4.0,
) -> Path:
    """Write one recorded episode as an animated GIF: obstacles with their ``d_safe`` circle, the
    target's path, the target's and each AUV's track so far, each AUV's position and heading, and
    the time in the title.

    ``trajectory`` is the form ``evaluation.json`` records its first episode in (``"trajectory"``):
    ``target`` ``[T, 2]``, ``auvs`` ``[T, N, 2]``, ``obstacles`` ``[K, 3]``, ``d_safe``, ``path``
    ``[P, 2]`` (optional), ``stride`` (env steps between rows) and ``dt``, and optionally
    ``headings`` ``[T, N]`` (rad; else the direction of motion). Row ``i`` is the state after
    ``i * stride + 1`` steps (the ``next`` states of a rollout). Every ``k``-th row is a frame,
    ``k`` the smallest giving at most ``frames`` of them, and the last row always is one. The figure
    is ``width`` inches wide at ``dpi``, as tall as the data's extent (equal aspect) needs."""
    path = gif_path(path)
    if frames < 1 or fps < 1:
        raise ValueError(f"save_episode_gif needs frames >= 1 and fps >= 1, got {frames} and {fps}")
    tgt = np.asarray(trajectory["target"], dtype=float).reshape(-1, 2)
    auv = np.asarray(trajectory["auvs"], dtype=float)
    if auv.ndim != 3 or auv.shape[-1] != 2 or len(auv) != len(tgt) or not len(tgt):
        raise ValueError(
            f"an episode needs target [T, 2] and auvs [T, N, 2] with T >= 1, got "
            f"{list(tgt.shape)} and {list(auv.shape)}"
        )
    heading = trajectory.get("headings")
    heading = (
        _headings(auv)
        if heading is None
        else np.asarray(heading, dtype=float).reshape(auv.shape[:2])
    )
    obstacles = np.asarray(trajectory.get("obstacles") or [], dtype=float).reshape(-1, 3)
    d_safe = float(trajectory.get("d_safe", 8.0))
    path_xy = trajectory.get("path")
    path_xy = None if path_xy is None else np.asarray(path_xy, dtype=float).reshape(-1, 2)
    stride, dt = int(trajectory.get("stride", 1)), float(trajectory.get("dt", 1.0))

    rows = list(range(0, len(tgt), math.ceil(len(tgt) / frames)))
    if rows[-1] != len(tgt) - 1:
        rows.append(len(tgt) - 1)
    danger = obstacles.copy()
    danger[:, 2] += d_safe  # the dashed circles belong in the picture too
    pts = np.concatenate(
        [
            tgt,
            auv.reshape(-1, 2),
            _obstacle_points(danger),
            np.zeros((0, 2)) if path_xy is None else path_xy,
        ],
        0,
    )
    lo, hi = pts.min(0) - pad, pts.max(0) + pad

    fig, ax = plt.subplots(figsize=_panel_size([pts], width, pad=pad), dpi=dpi)
    try:

        def draw(k: int) -> None:
            ax.clear()
            t = (k * stride + 1) * dt
            draw_trajectories(
                ax,
                tgt[: k + 1],
                auv[: k + 1],
                obstacles,
                d_safe,
                path_xy=path_xy,
                title=f"{title}, t = {t:.0f} s" if title else f"t = {t:.0f} s",
            )
            # draw_trajectories marks where each AUV is now with a "^", in AUV order: turn it to
            # the AUV's heading
            now = [ln for ln in ax.lines if ln.get_marker() == "^"]
            for ln, psi in zip(now, heading[k], strict=False):
                ln.set_marker(MarkerStyle(_DART, transform=Affine2D().rotate(psi - np.pi / 2)))
                ln.set_markersize(11)
                ln.set_zorder(4)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])

        # Lay the figure out and place the legend once, on the last frame (it holds all the data),
        # so neither moves while the episode plays.
        draw(rows[-1])
        span = hi - lo
        _fit_height(fig, ax, float(span[1] / span[0]))
        fig.canvas.draw()
        legend = ax.get_legend()
        loc = tuple(legend.get_window_extent().transformed(ax.transAxes.inverted()).p0)
        writer = _GifWriter(fps=fps)
        with atomic_path(path) as tmp, writer.saving(fig, tmp, dpi):
            for k in rows:
                draw(k)
                ax.legend(loc=loc, fontsize=8)
                writer.grab_frame()
    finally:
        plt.close(fig)
    return path
