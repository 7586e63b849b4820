"""One training loop for every learner: its settings, data sources, episode statistics,
validation and checkpoints.

A new algorithm needs only these names (docs/architecture.md, "How to add a learner"):
:class:`~fisher_rl.algos.learner.Learner` and
:class:`~fisher_rl.algos.learner.AlgorithmConfig` to subclass, the run's :class:`ExperimentConfig`,
and the :class:`Trainer` that runs a learner on the source :func:`make_source` builds for it
(:class:`OffPolicySource`, :class:`OnPolicySource` or :class:`OfflineSource`); :func:`fit` does
all of it in one call. Modules: ``config`` (:class:`ExperimentConfig`), ``fit`` (:func:`fit`),
``trainer`` (:class:`Trainer`), ``sources`` (the data sources), ``collection`` (the collector and
its episodes in flight), ``replay`` (the replay buffer and its saved state), ``episodes`` (episode
statistics of the training env), ``loggers`` (the TorchRL logger and its rewind on resume).
"""

from .config import ExperimentConfig
from .episodes import EpisodeStats, base_env, training_env
from .fit import fit
from .sources import Iteration, OfflineSource, OffPolicySource, OnPolicySource, make_source
from .trainer import Trainer

__all__ = [
    "Trainer",
    "ExperimentConfig",
    "fit",
    "Iteration",
    "OffPolicySource",
    "OnPolicySource",
    "OfflineSource",
    "make_source",
    "EpisodeStats",
    "training_env",
    "base_env",
]
