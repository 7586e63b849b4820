"""Trajectory figures are sized to their data: equal-aspect axes that fill the canvas."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import fisher_rl
from fisher_rl.eval import plots
from fisher_rl.eval.rollout import rollout_episodes
from fisher_rl.experts.pursuit import PursuitPolicy

torch.set_num_threads(1)


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions would save, kept open for measuring."""
    kept = []

    def keep(fig, path):
        fig.canvas.draw()
        kept.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    yield kept
    for fig in kept:
        plots.plt.close(fig)


def _fill(fig) -> float:
    """The share of the figure's area that its visible axes cover."""
    return sum(
        ax.get_position().width * ax.get_position().height for ax in fig.axes if ax.get_visible()
    )


def _box_ratio(fig, ax) -> float:
    """Height / width of ``ax`` in inches."""
    w, h = ax.get_position().size * fig.get_size_inches()
    return h / w


def test_a_wide_scenario_makes_a_wide_figure_that_its_axes_fill(tmp_path, figures):
    env = fisher_rl.make_env(1, num_envs=1, n_agents=3)  # a gentle wave 81 m long, about 10 m high
    td = rollout_episodes(env, PursuitPolicy.for_env(env))
    plots.plot_rollout(env, td, tmp_path / "trajectory.png", title="scenario 1")
    (fig,) = figures
    valid = td["valid"][0]
    pts = np.concatenate(
        [
            td["next", "agents", "position"][0][valid].reshape(-1, 2).numpy(),
            td["next", "target", "position"][0][valid].numpy(),
            env.scenario.path.sample().numpy(),
        ]
    )
    span = pts.max(0) - pts.min(0) + 2 * 6.0  # no obstacle; the 6 m margin on each side
    data_ratio = span[1] / span[0]
    assert data_ratio < 0.5  # wide
    w, h = fig.get_size_inches()
    assert h / w == pytest.approx(data_ratio, rel=0.25)
    assert _fill(fig) > 0.6
    (ax,) = fig.axes
    x, y = ax.get_xlim(), ax.get_ylim()  # the whole margin-padded box shows, at equal aspect
    assert x[0] <= pts[:, 0].min() - 6 + 1e-6 and x[1] >= pts[:, 0].max() + 6 - 1e-6
    assert y[0] <= pts[:, 1].min() - 6 + 1e-6 and y[1] >= pts[:, 1].max() + 6 - 1e-6
    assert (y[1] - y[0]) / (x[1] - x[0]) == pytest.approx(_box_ratio(fig, ax), rel=0.02)


def _panel(axis: int, length: float, title: str) -> dict:
    """A track of ``length`` m along x (``axis=0``) or y (1) with two AUVs 10 m beside it, and an
    obstacle (radius 4, d_safe 8) 22 m off the track: with the 6 m margin, the box is
    ``length + 12`` m along the track and 10 + 22 + 4 + 8 + 2 * 6 = 56 m across."""
    s = np.linspace(0.0, length, 50)
    along = np.stack([s, np.zeros_like(s)], 1)
    tgt = along if axis == 0 else along[:, ::-1]
    side = np.array([0.0, 10.0]) if axis == 0 else np.array([10.0, 0.0])
    obstacle = [60.0, 22.0, 4.0] if axis == 0 else [22.0, 60.0, 4.0]
    return {
        "title": title,
        "target_xy": tgt,
        "auv_xy": np.stack([tgt + side, tgt - side], 1),
        "obstacles": [obstacle],
        "d_safe": 8.0,
    }


@pytest.mark.parametrize("axis, length, n, ncols", [(0, 150.0, 2, 1), (1, 120.0, 3, 3)])
def test_panels_take_the_shape_of_their_data_and_fill_the_figure(
    tmp_path, figures, axis, length, n, ncols
):
    panels = [_panel(axis, length, m) for m in ("fisher", "madac", "gail")[:n]]
    plots.plot_trajectory_panels(panels, tmp_path / "t.png", title="first episodes")
    (fig,) = figures
    shown = [ax for ax in fig.axes if ax.get_visible()]
    # wide: stacked; tall: a row
    assert len(shown) == len(panels) and fig.axes[0].get_gridspec().ncols == ncols
    data_ratio = 56.0 / (length + 12.0) if axis == 0 else (length + 12.0) / 56.0
    for ax in shown:
        assert _box_ratio(fig, ax) == pytest.approx(data_ratio, rel=0.1)
        assert np.allclose(
            [*ax.get_xlim(), *ax.get_ylim()], [*shown[0].get_xlim(), *shown[0].get_ylim()]
        )  # one scale
    assert _fill(fig) > 0.6


def test_render_frames_have_the_scenarios_shape_and_one_size():
    env = fisher_rl.make_env(1, num_envs=1, n_agents=2)
    td = env.reset()
    first = env.render()
    action = torch.tensor([1.0, 0.0]).expand(1, 2, 2)
    for _ in range(5):
        td = env.step(td.set(("agents", "action"), action.clone()))["next"]
    later = env.render()
    # scenario 1 is wide
    assert later.shape == first.shape and first.shape[1] > 1.4 * first.shape[0]
