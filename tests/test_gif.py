"""The episode GIF (eval/plots.save_episode_gif) and stage=evaluate's ``evaluate.gif``: written
atomically, one frame per k-th recorded row, sized to the scene, bad paths refused in one line."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

import fisher_rl.experts.demos as demos
import fisher_rl.utils.io as io_utils
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.eval.plots import save_episode_gif
from fisher_rl.stages import STAGES

from .helpers import SHORT_SCENARIO, ideal_tracker, one_env

register_configs()
torch.set_num_threads(1)


def _episode(rows: int, with_headings: bool = True) -> dict:
    """A recorded episode in evaluation.json's ``trajectory`` form: two AUVs beside a target
    going east past one obstacle (a wide scene)."""
    x = np.linspace(0.0, 100.0, rows)
    tgt = np.stack([x, 2.0 * np.sin(x / 20.0)], 1)
    auv = np.stack([tgt + [-8.0, 8.0], tgt + [-8.0, -8.0]], 1)
    ep = {
        "target": tgt.tolist(),
        "auvs": auv.tolist(),
        "obstacles": [[30.0, 14.0, 4.0]],
        "d_safe": 8.0,
        "path": tgt.tolist(),
        "stride": 5,
        "dt": 0.08,
    }
    if with_headings:
        ep["headings"] = np.zeros((rows, 2)).tolist()
    return ep


def test_episode_gif_is_atomic_with_one_frame_per_kth_row(tmp_path, monkeypatch):
    renames = []
    real_replace = os.replace

    def replace(src, dst):
        renames.append((os.fspath(src), os.fspath(dst), os.path.getsize(src)))
        real_replace(src, dst)

    monkeypatch.setattr(io_utils.os, "replace", replace)
    out = tmp_path / "new" / "episode.gif"  # a folder that does not exist yet
    # 37 rows, at most 10 frames: every 4th row (0, 4, ..., 36), the last row among them
    assert save_episode_gif(_episode(37), out, frames=10, fps=10, width=5.0, dpi=60) == out
    assert renames == [
        (str(out.with_name(f".episode.gif.tmp-{os.getpid()}")), str(out), out.stat().st_size)
    ]
    assert sorted(p.name for p in out.parent.iterdir()) == ["episode.gif"]
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 10 and im.info["duration"] == 100
        w, h = im.size
    assert w == 300 and 0.35 * w <= h < w  # 5 in at 60 dpi, as tall as the wide scene needs
    assert out.stat().st_size < 200_000

    # fewer rows than frames: one frame a row; no headings recorded: drawn from the motion
    save_episode_gif(_episode(7, with_headings=False), out, frames=120, dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 7 and im.size[0] == 200


@pytest.mark.parametrize(
    "name, words",
    [
        ("clip.png", "must end in .gif"),
        ("clip", "must end in .gif"),
        ("afile/clip.gif", "cannot create the folder"),
        ("afile/sub/clip.gif", "cannot create the folder"),
        ("adir.gif", "is a directory"),
    ],
)
def test_bad_gif_paths_are_one_line_value_errors(tmp_path, name, words):
    (tmp_path / "afile").write_text("a file, not a folder")
    (tmp_path / "adir.gif").mkdir()
    bad = tmp_path / name
    with pytest.raises(ValueError) as exc:
        save_episode_gif(_episode(5), bad)
    msg = str(exc.value)
    assert words in msg and str(bad) in msg and "\n" not in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.gif", "afile"]


# --------------------------------------------------------------------------- stage=evaluate
@pytest.fixture
def short_scenario(tmp_path, monkeypatch):
    """The 60-step scenario in ``tmp_path`` (the cwd), with the stand-in tracker as the experts'."""
    monkeypatch.setattr(
        demos, "load_waypoint_tracker", lambda path=None, device="cpu": ideal_tracker
    )
    monkeypatch.chdir(tmp_path)
    scen = tmp_path / "short.yaml"
    OmegaConf.save(OmegaConf.create(SHORT_SCENARIO), scen)
    return scen


def test_evaluate_writes_the_first_episode_as_gif(tmp_path, short_scenario):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config",
            overrides=one_env(
                [
                    "stage=evaluate",
                    f"scenario={short_scenario}",
                    "evaluate.policy=experts",
                    "evaluate.episodes=1",
                    "evaluate.plot=false",
                    "evaluate.gif=true",
                    f"paths.data={tmp_path}",
                ]
            ),
        )
    report = STAGES["evaluate"](cfg)
    gif = tmp_path / "episode.gif"  # true: episode.gif in the run directory
    rows = len(report["trajectory"]["auvs"])  # every 5th step of the 60-step episode
    assert rows == 12
    with Image.open(gif) as im:
        assert im.n_frames == rows and im.size[0] == 400
    assert not list(tmp_path.glob(".*tmp*"))


def test_cli_refuses_a_bad_gif_path_before_evaluating(
    tmp_path, short_scenario, monkeypatch, capsys
):
    from fisher_rl.__main__ import main

    bad = tmp_path / "clip.png"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "fisher_rl",
            "stage=evaluate",
            f"scenario={short_scenario}",
            "evaluate.policy=experts",
            "evaluate.episodes=1",
            f"evaluate.gif={bad}",
            f"paths.data={tmp_path}",
            "hydra.run.dir=.",
            "hydra.output_subdir=null",
            "hydra/job_logging=disabled",
            "hydra/hydra_logging=disabled",
        ],
    )
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: GIF path {bad} must end in .gif"]
    assert not (tmp_path / "evaluation.json").exists() and not bad.exists()
