"""The experiment's settings: everything about a training run that is not the algorithm's.

After BenchMARL's ``ExperimentConfig``: the budget, how online data is collected and replayed,
validation, the choice of the kept policy, early stopping, checkpoints, logging and threads are
defined here once, and every learner's stage holds one (``<stage>.experiment.*``, e.g.
``madac.experiment.episodes``) beside its algorithm's own settings (``<stage>.algo.*``). A stage
gives it defaults of its own (:func:`experiment`), never new fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..choices import LoggerBackend, Selection

__all__ = ["ExperimentConfig", "experiment"]


@dataclass
class ExperimentConfig:
    """One training run's loop (see the module docstring)."""

    # -- budget: online in episodes or env frames (whichever ends first), offline in updates
    episodes: int = 10**9
    total_frames: int | None = None
    updates: int = 0
    # -- collection (online sources)
    frames_per_batch: int = 200  # frames collected between update phases (all envs together)
    warmup_steps: int = 1000  # off-policy: uniform-random frames before learning starts
    utd: float = 1.0  # off-policy: gradient updates per collected frame
    buffer_size: int = 1_000_000  # off-policy: replay capacity (transitions)
    batch_size: int = 256  # samples per update (replay rows, dataset rows or sequences)
    # -- validation, selection, early stopping
    # validation every this many episodes (online) or updates (offline); 0: at the end
    eval_interval: int = 0
    eval_episodes: int | None = None  # validation episodes per task (None: the suite's)
    # policy.pt: the best validation policy, the best danger-free one, or the last
    select: Selection = Selection.best
    # stop after this many validations in a row without a new best (0: the whole budget)
    patience: int = 0
    min_delta: float = 0.0  # a new best for patience must beat the old one by more than this
    # patience counts from this many episodes (online) / updates (offline) on
    patience_after: int = 0
    # online: and from this many env frames on (episodes are short while a policy loses the target
    # early, so an episode count alone can start patience within the first few
    # full-length episodes' frames)
    patience_after_frames: int = 0
    # -- checkpoints, logging, threads
    # checkpoint.pt every this many episodes / updates; 0: at the end only
    checkpoint_interval: int = 0
    log_interval: int = 1  # offline: updates between logged training losses
    logger: LoggerBackend = LoggerBackend.csv
    progress: bool = True  # tqdm bar
    num_threads: int = 1

    def __post_init__(self) -> None:
        self.select = Selection.coerce(self.select, "select")
        self.logger = LoggerBackend.coerce(self.logger, "logger")
        for name in (
            "episodes",
            "frames_per_batch",
            "buffer_size",
            "batch_size",
            "log_interval",
            "num_threads",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"experiment.{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "updates",
            "warmup_steps",
            "utd",
            "eval_interval",
            "patience",
            "min_delta",
            "patience_after",
            "patience_after_frames",
            "checkpoint_interval",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"experiment.{name} must be >= 0, got {getattr(self, name)}")
        if self.total_frames is not None and self.total_frames < 1:
            raise ValueError(
                f"experiment.total_frames must be >= 1 or null, got {self.total_frames}"
            )
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(
                "experiment.eval_episodes must be >= 1 or null (the suite's), got "
                f"{self.eval_episodes}"
            )


def experiment(**defaults):
    """A ``field`` of a stage's config: an :class:`ExperimentConfig` with that stage's defaults."""
    return field(default_factory=lambda: replace(ExperimentConfig(), **defaults))
