"""The learners' loggers (:func:`fisher_rl.train.loggers.make_logger`), each read back with its own
tool's reader: CSV files, wandb's offline-run reader (``wandb leet history``) and MLflow's
``MlflowClient`` on the file store."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fisher_rl.train.loggers import make_logger

SCALARS = [("train/loss", 0.5, 10), ("train/loss", 0.25, 20), ("eval/score", 0.75, 20)]


def _log(logger) -> None:
    for name, value, step in SCALARS:
        logger.log_scalar(name, value, step=step)


def test_csv_logger_rows_read_back(tmp_path):
    logger = make_logger(tmp_path, "madac", "csv")
    _log(logger)
    rows = (tmp_path / "madac" / "scalars" / "train" / "loss.csv").read_text().split()
    assert [tuple(map(float, r.split(","))) for r in rows] == [(10, 0.5), (20, 0.25)]


def test_wandb_offline_run_reads_back_with_wandb(tmp_path):
    pytest.importorskip("wandb")
    logger = make_logger(tmp_path, "madac", "wandb")
    _log(logger)
    logger.experiment.finish()
    (run_dir,) = (tmp_path / "wandb").glob("offline-run-*")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "wandb",
            "leet",
            "history",
            str(run_dir),
            "--keys",
            "train/*,eval/*",
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    history = json.loads(out.stdout)
    assert history["run_name"] == "madac" and history["source"]["project"] == "fisher_rl"
    loss = [(r["train/step"], r["train/loss"]) for r in history["rows"] if "train/loss" in r]
    score = [(r["eval/step"], r["eval/score"]) for r in history["rows"] if "eval/score" in r]
    assert loss == [(10, 0.5), (20, 0.25)] and score == [(20, 0.75)]


def test_mlflow_file_store_reads_back_with_mlflow_client(tmp_path):
    pytest.importorskip("mlflow")
    import mlflow
    from mlflow.tracking import MlflowClient

    first = make_logger(tmp_path / "a", "madac", "mlflow")
    first.log_scalar("train/loss", 1.0, step=1)
    logger = make_logger(tmp_path / "b", "maigdt", "mlflow")  # a second stage of one process
    _log(logger)
    mlflow.end_run()
    client = MlflowClient(tracking_uri=(tmp_path / "b" / "mlruns").as_uri())
    (run,) = client.search_runs([client.get_experiment_by_name("maigdt").experiment_id])
    history = [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, "train/loss")]
    assert history == [(10, 0.5), (20, 0.25)]
    assert [
        (m.step, m.value) for m in client.get_metric_history(run.info.run_id, "eval/score")
    ] == [(20, 0.75)]
    earlier = MlflowClient(tracking_uri=(tmp_path / "a" / "mlruns").as_uri())
    (run_a,) = earlier.search_runs([earlier.get_experiment_by_name("madac").experiment_id])
    assert run_a.info.status == "FINISHED"  # ended when the next stage's logger opened


def test_a_missing_logger_package_or_bad_name_is_one_line(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    with pytest.raises(
        ValueError, match=r"needs the wandb package: pip install 'fisher_rl\[wandb\]'"
    ):
        make_logger(tmp_path, "madac", "wandb")
    with pytest.raises(ValueError, match="logger must be one of"):
        make_logger(tmp_path, "madac", "neptune")
    assert make_logger(tmp_path, "madac", "none") is None
