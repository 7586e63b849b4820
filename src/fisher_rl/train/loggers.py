"""The TorchRL logger of a training run, and its rewind when the run resumes from a checkpoint."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from torchrl.record.loggers import get_logger
from torchrl.record.loggers.csv import CSVLogger

from ..choices import LoggerBackend
from ..utils.io import atomic_write_text

__all__ = ["make_logger", "rewind_logger"]

#: the optional package each logger needs beyond the base install, and its extra
_LOGGER_PACKAGES = {"wandb": "wandb", "mlflow": "mlflow"}


def make_logger(run_dir, exp_name: str, backend: str = "csv"):
    """A TorchRL logger (``torchrl.record.loggers.get_logger``) writing under ``run_dir``; ``none``
    gives ``None``:

    * ``csv``: ``<run_dir>/<exp_name>/scalars/*.csv``; ``tensorboard``: ``<run_dir>/<exp_name>/``;
    * ``wandb``: an offline run in ``<run_dir>/wandb/offline-run-*`` (project ``fisher_rl``, run
      name ``exp_name``; ``wandb sync`` uploads it), a new run per call;
    * ``mlflow``: the file store ``<run_dir>/mlruns`` (experiment ``exp_name``); a run of an
      earlier stage still active in this process is ended first.

    wandb and mlflow are the optional extras ``fisher_rl[wandb]`` and ``fisher_rl[mlflow]``."""
    backend = LoggerBackend.coerce(backend, "logger")
    if backend == LoggerBackend.none:
        return None
    package = _LOGGER_PACKAGES.get(str(backend))
    if package is not None and importlib.util.find_spec(package) is None:
        raise ValueError(
            f"logger={backend} needs the {package} package: pip install 'fisher_rl[{package}]'"
        )
    run_dir = Path(run_dir)
    if backend == LoggerBackend.wandb:
        offline = {"mode": "offline", "project": "fisher_rl", "reinit": "create_new"}
        return get_logger("wandb", str(run_dir), exp_name, wandb_kwargs=offline)
    if backend == LoggerBackend.mlflow:
        import mlflow  # an optional dependency: imported when asked for (no import cycle)

        # TorchRL hands MLflow a file:// store, which MLflow 3 serves only when asked to
        os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        if mlflow.active_run() is not None:  # TorchRL's logger logs to the active run
            mlflow.end_run()
        return get_logger("mlflow", str(run_dir / "mlruns"), exp_name)
    return get_logger(str(backend), str(run_dir), exp_name)


def rewind_logger(logger, step: int) -> None:
    """Drop what ``logger`` holds past ``step``, the step of the checkpoint a run resumes from.

    A killed run logged past its last checkpoint; the resumed run logs those steps again. Without
    this, TorchRL's CSV files (opened for appending) would hold the replayed points twice and a
    curve read from them would double back. CSV rows with a larger step are removed (each file
    rewritten atomically); TensorBoard gets the purge event its ``SummaryWriter(purge_step=...)``
    writes, so its reader drops the older events from ``step + 1`` on. A resumed run's wandb and
    MLflow loggers are new runs, with nothing to cut."""
    if logger is None:
        return
    if isinstance(logger, CSVLogger):
        experiment = logger.experiment
        scalars = Path(experiment.log_dir, "scalars")
        for key in [
            k
            for k in experiment.files
            if Path(k).parent.resolve().is_relative_to(scalars.resolve())
        ]:
            # an open append handle would go on writing to the replaced file
            experiment.files.pop(key).close()
        for path in sorted(scalars.rglob("*.csv")):
            rows = path.read_text().splitlines(keepends=True)
            kept = [r for r in rows if r.strip() and int(float(r.split(",", 1)[0])) <= step]
            if len(kept) != len(rows):
                atomic_write_text(path, "".join(kept))
        return
    if type(logger).__name__ == "TensorboardLogger":
        # tensorboard is an optional dependency: imported when its logger
        # is in use (no import cycle)
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog

        writer = logger.experiment.file_writer
        writer.add_event(Event(step=step + 1, file_version="brain.Event:2"))
        writer.add_event(Event(step=step + 1, session_log=SessionLog(status=SessionLog.START)))
        writer.flush()
