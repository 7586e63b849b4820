"""The TorchRL logger of a training run, and its rewind when the run resumes from a checkpoint."""

from __future__ import annotations

from pathlib import Path

from torchrl.record.loggers.csv import CSVLogger

from ..utils.io import atomic_write_text

__all__ = ["make_logger", "rewind_logger"]


def make_logger(run_dir, exp_name: str, backend: str = "csv"):
    """A TorchRL logger writing under ``run_dir``: ``csv`` (``<run_dir>/<exp_name>/scalars/*.csv``)
    or ``tensorboard``; ``none`` gives ``None``."""
    if backend == "none":
        return None
    if backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir))
    if backend == "tensorboard":  # an optional dependency: imported when asked for
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir))
    raise ValueError(f"unknown logger {backend!r}; expected csv, tensorboard or none")


def rewind_logger(logger, step: int) -> None:
    """Drop what ``logger`` holds past ``step``, the step of the checkpoint a run resumes from.

    A killed run logged past its last checkpoint; the resumed run logs those steps again. Without
    this, TorchRL's CSV files (opened for appending) would hold the replayed points twice and a
    curve read from them would double back. CSV rows with a larger step are removed (each file
    rewritten atomically); TensorBoard gets the purge event its ``SummaryWriter(purge_step=...)``
    writes, so its reader drops the older events from ``step + 1`` on."""
    if logger is None:
        return
    if isinstance(logger, CSVLogger):
        experiment = logger.experiment
        scalars = Path(experiment.log_dir, "scalars")
        for key in [k for k in experiment.files if Path(k).parent.resolve().is_relative_to(scalars.resolve())]:
            experiment.files.pop(key).close()  # an open append handle would go on writing to the replaced file
        for path in sorted(scalars.rglob("*.csv")):
            rows = path.read_text().splitlines(keepends=True)
            kept = [r for r in rows if r.strip() and int(float(r.split(",", 1)[0])) <= step]
            if len(kept) != len(rows):
                atomic_write_text(path, "".join(kept))
        return
    if type(logger).__name__ == "TensorboardLogger":
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog  # optional, as above

        writer = logger.experiment.file_writer
        writer.add_event(Event(step=step + 1, file_version="brain.Event:2"))
        writer.add_event(Event(step=step + 1, session_log=SessionLog(status=SessionLog.START)))
        writer.flush()
