"""One training loop for every learner: data sources, episode statistics, validation and checkpoints.

A new algorithm needs only these names (docs/architecture.md, "How to add a learner"):
:class:`Learner` to subclass, a source (:class:`OffPolicySource`, :class:`OnPolicySource` or
:class:`OfflineSource`), and the :class:`Trainer` that runs them.
"""

from .episodes import EpisodeStats, base_env, training_env
from .learner import Learner
from .sources import OfflineSource, OffPolicySource, OnPolicySource
from .trainer import LoopConfig, Trainer

__all__ = ["Learner", "Trainer", "LoopConfig", "OffPolicySource", "OnPolicySource", "OfflineSource", "EpisodeStats",
           "training_env", "base_env"]
