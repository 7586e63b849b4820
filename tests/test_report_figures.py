"""The report's figures and paths: each training stage's curve on its own x axis, a suptitle
clear of the panels' titles, and a registry report that names no machine's folders."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from torch import nn

from fisher_rl.algos.registry import save_policy_file
from fisher_rl.eval import plots
from fisher_rl.eval.report import _curve_of_rows, _training_curves, build_report
from fisher_rl.eval.results import file_sha256, make_portable, publish

#: validation rows as the trainer writes them: MADAC online, MAIGDT offline (frames, episodes 0)
MADAC_ROWS = [
    {"frames": 5000, "episodes": 6, "updates": 1050, "score": 0.1},
    {"frames": 7000, "episodes": 10, "updates": 1550, "score": 0.6},
]
MAIGDT_ROWS = [
    {"frames": 0, "episodes": 0, "updates": u, "score": s}
    for u, s in [(400, 0.7), (200, 0.4), (800, 0.8)]
]


@pytest.fixture
def closed_figures(monkeypatch):
    """Every figure the plot functions saved, kept open (their close is put off to the end of the
    test) to measure as it was written."""
    kept = []
    close = plots.plt.close
    monkeypatch.setattr(plots.plt, "close", kept.append)
    yield kept
    for fig in kept:
        close(fig)


def test_an_offline_runs_curve_is_against_updates():
    kind, x, y = _curve_of_rows(MAIGDT_ROWS)
    assert kind == "updates" and x.tolist() == [200, 400, 800] and y.tolist() == [0.4, 0.7, 0.8]
    kind, x, _ = _curve_of_rows(MADAC_ROWS)
    assert kind == "episodes" and x.tolist() == [6, 10]
    assert (
        _curve_of_rows([{"frames": 0, "episodes": 0, "updates": 800, "score": 0.5}])[0] == "updates"
    )


def test_each_stage_gets_its_own_curve():
    evals = [
        {
            "method": "madac",
            "seed": 0,
            "validation_curve": MADAC_ROWS,
            "_path": "madac_seed0/e.json",
        },
        {
            "method": "fisher",
            "seed": 0,
            "validation_curve": MAIGDT_ROWS,
            "_path": "fisher_seed0/e.json",
        },
    ]
    curves = _training_curves(evals)
    assert set(curves) == {"episodes", "updates"}
    assert list(curves["episodes"]) == ["madac"] and list(curves["updates"]) == ["fisher"]


def test_curves_legend_only_what_is_drawn_and_fit_the_y_range(tmp_path, closed_figures):
    series = {
        "fisher": [
            (np.array([200, 400, 800]), np.array([0.4, 0.7, 0.8])),
            (np.array([200, 400, 800]), np.array([0.5, 0.6, 0.9])),
        ],
        "one_point": [(np.array([800.0]), np.array([0.3]))],
        "no_finite": [(np.array([1.0, 2.0]), np.array([np.nan, np.nan]))],
        "repeated_x": [(np.array([0.0, 0.0, 0.0]), np.array([0.2, -1.8, 0.4]))],
    }
    plots.plot_curves(series, tmp_path / "c.png", xlabel="updates")
    (fig,) = closed_figures
    ax = fig.axes[0]
    handles, labels = ax.get_legend_handles_labels()
    assert labels == ["fisher (2 seeds)", "one_point (1 seed)", "repeated_x (1 seed)"]
    for line in handles:  # a line with points, or a single point drawn as a marker
        assert len(line.get_xdata()) > 1 or line.get_marker() == "o"
    # repeated x keeps its last point (0.4); the y range is that of the lines and bands drawn
    lo, hi = ax.get_ylim()
    assert -0.1 < lo < 0.3 and 0.9 < hi < 1.1


def _gaps_below_suptitle(fig) -> list[float]:
    """Inches from each visible axes title's top to the suptitle's foot."""
    renderer = fig.canvas.get_renderer()
    foot = fig._suptitle.get_window_extent(renderer).y0
    return [
        (foot - ax.title.get_window_extent(renderer).y1) / fig.dpi
        for ax in fig.axes
        if ax.get_visible() and ax.get_title()
    ]


@pytest.mark.parametrize("n_panels", [3, 5])
def test_the_suptitle_stands_clear_of_the_panel_titles(tmp_path, closed_figures, n_panels):
    t = np.linspace(0, 1, 50)
    target = np.stack([80 * t - 40, 20 * np.sin(6 * t)], 1)
    rng = np.random.default_rng(0)
    panels = [
        {
            "title": f"method {i} (seed 0)",
            "target_xy": target,
            "auv_xy": np.stack([target + rng.normal(0, 15, 2) for _ in range(4)], 1),
            "obstacles": [[0.0, 18.0, 7.2], [0.0, -18.0, 7.2]],
            "d_safe": 8.0,
        }
        for i in range(n_panels)
    ]
    plots.plot_trajectory_panels(
        panels, tmp_path / "t.png", title="Scenario 4, N = 4: first episode"
    )
    (fig,) = closed_figures
    fig.canvas.draw()
    gaps = _gaps_below_suptitle(fig)
    assert len(gaps) == n_panels and min(gaps) >= 0.1


# --------------------------------------------------------------------------- registry paths
def _policy(path):
    return save_policy_file(
        path,
        {"actor": nn.Linear(2, 2)},
        {"algo": "maigdt", "config_hash": "abc", "git_commit": "c0"},
    )


def _entry(machine_dir, policy):
    return {
        "kind": "fisher_rl.evaluation",
        "version": 2,
        "method": "fisher",
        "algo": "maigdt",
        "seed": 0,
        "policy": str(policy),
        "checkpoint": str(policy),
        "scenario": "1",
        "n_agents": 2,
        "reward": "mixed",
        "suite": {"name": "test", "purpose": "test", "episodes": 1, "seed": 0},
        "n_episodes": 1,
        "summary": {"normalised_return": {"mean": 0.5, "std": 0.0}},
        "rows": [{"episode": 0, "normalised_return": 0.5}],
        "policy_sha256": file_sha256(policy),
        "config_hash": "abc",
        "train_commit": "c0",
        "validation_curve": MAIGDT_ROWS,
    }


def test_a_registry_report_names_no_machine_folder(tmp_path, monkeypatch):
    machine = tmp_path / "machine" / "pipeline" / "maigdt-1234"
    policy = _policy(machine / "policy.pt")
    registry = tmp_path / "repo" / "results" / "exp"
    entry = publish(registry, _entry(machine, policy), policy)
    saved = json.loads(entry.read_text())
    assert saved["policy"] == saved["checkpoint"] == "fisher_seed0/policy.pt"
    assert (registry / saved["policy"]).is_file()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the report is not built from the registry's checkout
    out = registry / "report"
    build_report([registry], out)
    text = (out / "report.md").read_text() + (out / "report.json").read_text()
    assert str(tmp_path) not in text and not re.search(r"(^|[\s`\"(])/[A-Za-z]", text)
    assert "1 evaluation(s) under `../fisher_seed0`." in text and "Stage 2 (offline RL)" in text


def test_make_portable_rewrites_old_entries_and_nothing_else(tmp_path):
    machine = tmp_path / "machine" / "maigdt-1234"
    policy = _policy(machine / "policy.pt")
    registry = tmp_path / "results" / "exp"
    run = registry / "fisher_seed0"
    run.mkdir(parents=True)
    (run / "policy.pt").write_bytes(policy.read_bytes())
    old = {**_entry(machine, policy), "experiment": "exp", "run": "fisher_seed0"}
    (run / "evaluation_test.json").write_text(json.dumps(old, indent=1))
    experts = registry / "experts"
    experts.mkdir()
    reference = {
        **old,
        "method": "experts",
        "policy": "experts",
        "checkpoint": None,
        "run": "experts",
    }
    (experts / "evaluation_test.json").write_text(json.dumps(reference, indent=1))
    assert make_portable(registry) == [run / "evaluation_test.json"]
    new = json.loads((run / "evaluation_test.json").read_text())
    assert list(new) == list(old) and new["policy"] == new["checkpoint"] == "fisher_seed0/policy.pt"
    assert {k: v for k, v in new.items() if k not in ("policy", "checkpoint")} == {
        k: v for k, v in old.items() if k not in ("policy", "checkpoint")
    }
    assert json.loads((experts / "evaluation_test.json").read_text()) == reference
    assert make_portable(registry) == []  # done once
