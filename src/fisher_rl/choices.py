"""The fixed sets of values that config settings choose from, one ``Enum`` per set.

A structured-config field typed with one of these lets Hydra refuse a bad value at composition
with a message that lists the allowed ones (``Invalid value 'bogus', expected one of [scale,
dataset]``), instead of the run failing later in hand-written checks.

Each member's name is its value, because OmegaConf reads an override by member name
(``maigdt.algo.obs_norm=dataset``). The members are ``str`` and behave as their value everywhere
a plain string did: they compare and hash equal to it, ``str()`` and f-strings give it (file
names and messages built from settings stay the same), and ``json.dumps`` writes it (config
hashes and artefact keys are unchanged). Two things still see the Enum: ``repr()``, and pickling,
which is why :func:`~fisher_rl.utils.torch_files.to_plain` writes members as their value into
checkpoints (read back with ``weights_only=True``).

Dataclasses built from Python accept the plain strings: their ``__post_init__`` turns them into
members with :meth:`Choice.coerce`, which fails with one line listing the values.
"""

from __future__ import annotations

from enum import Enum
from typing import Any

__all__ = [
    "Choice",
    "RewardSetting",
    "TeamAggregate",
    "DiscriminatorMode",
    "ObsNorm",
    "Sampling",
    "LRSchedule",
    "ActionLabel",
    "LoggerBackend",
    "Selection",
    "Compression",
    "DistanceLoss",
    "SuitePurpose",
    "RolloutPolicy",
    "AbsorbingWeighting",
    "TrainConditions",
    "DemoConditions",
]


class Choice(str, Enum):
    """A ``str`` Enum that formats as its value (Python 3.11's ``str()`` of a mixed-in Enum gives
    ``'ObsNorm.dataset'``, which would leak into file names and messages)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """The allowed values, in declaration order."""
        return tuple(str(m.value) for m in cls)

    @classmethod
    def coerce(cls, value: Any, what: str, message: str | None = None):
        """``value`` (a member or its string) as a member; otherwise a ``ValueError`` of one line:
        ``message`` (formatted with ``value`` and ``values``) or "<what> must be one of [...], got
        ...". The config schemas' ``MISSING`` (``"???"``) passes through unchanged."""
        if value == "???":
            return value
        try:
            return cls(value)
        except ValueError:
            template = message or "{what} must be one of {values}, got {value!r}"
            raise ValueError(
                template.format(what=what, values=list(cls.values()), value=value)
            ) from None


class RewardSetting(Choice):
    """Eq. 15's weights (w1, w2) of the team term r_tc and the per-AUV term r_ti."""

    cooperative = "cooperative"  # (1, 0)
    mixed = "mixed"  # (0.5, 0.5)
    split = "split"  # (0, 1)


class TeamAggregate(Choice):
    """How the team term r_tc aggregates the per-AUV r_ti."""

    min = "min"
    max = "max"


class DiscriminatorMode(Choice):
    """One discriminator over all AUVs (MADAC, the GAIL baseline) or one per AUV (MAIDAC)."""

    centralized = "centralized"
    decentralized = "decentralized"


class ObsNorm(Choice):
    """MAIGDT's input normalisation: a fixed scale, or per-feature
    statistics of the training data."""

    scale = "scale"
    dataset = "dataset"


class Sampling(Choice):
    """How MAIGDT draws training slices: by episode, by start step, or by dataset file."""

    episode = "episode"
    step = "step"
    file = "file"


class LRSchedule(Choice):
    """MAIGDT's learning rate after the warm-up."""

    constant = "constant"
    cosine = "cosine"


class ActionLabel(Choice):
    """The action an offline dataset records: the noisy one executed, or the policy's
    noise-free one (DART)."""

    executed = "executed"
    clean = "clean"


class LoggerBackend(Choice):
    """Where a learner logs its scalars (through TorchRL's ``get_logger``): CSV or TensorBoard
    files, an offline wandb run or an MLflow file store in the run directory, or nowhere."""

    csv = "csv"
    tensorboard = "tensorboard"
    wandb = "wandb"
    mlflow = "mlflow"
    none = "none"


class Selection(Choice):
    """The policy a training run keeps as ``policy.pt``: the best on validation, the best among the
    validation evaluations without danger time (``safe``), or the last one."""

    best = "best"
    safe = "safe"
    last = "last"


class Compression(Choice):
    """The chunk compression of MCAP files."""

    zstd = "zstd"
    lz4 = "lz4"
    none = "none"


class DistanceLoss(Choice):
    """The critic's regression loss in TorchRL's losses (``loss_function``)."""

    l1 = "l1"
    l2 = "l2"
    smooth_l1 = "smooth_l1"


class SuitePurpose(Choice):
    """What an evaluation suite is for: choosing among a run's policies, or reporting them."""

    validation = "validation"
    test = "test"


class RolloutPolicy(Choice):
    """The hand-written policies ``stage=rollout`` runs."""

    pursuit = "pursuit"


class AbsorbingWeighting(Choice):
    """How DAC's absorbing rows weigh in the discriminator's loss and the critic's batches.

    ``uniform``: as often as the replay buffer holds them (DAC's); ``share``: a fixed share of
    every batch; ``occupancy``: as the policy's discounted occupancy weighs the absorbing state
    (one row stands for the ``1 / (1 - gamma)`` steps it lasts)."""

    uniform = "uniform"
    share = "share"
    occupancy = "occupancy"


class TrainConditions(Choice):
    """The episode conditions training envs (and the expert demonstrations) draw from: the nominal
    scenario, or the perturbation family of the validation suite, redrawn every episode."""

    nominal = "nominal"
    suite = "suite"


class DemoConditions(Choice):
    """The episode conditions of the expert demonstrations: the expert stage's own disturbances
    (``expert.start_jitter`` ...), or the perturbation family of the validation suite."""

    own = "own"
    suite = "suite"
