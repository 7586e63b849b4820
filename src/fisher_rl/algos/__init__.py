"""Learning algorithms, one module each, built from TorchRL losses and modules.

* :mod:`.learner`: the :class:`~.learner.Learner` protocol, :class:`~.learner.AlgorithmConfig`
  and :class:`~.learner.AgentSpecs` (what a learner is built from).
* :mod:`.common`: the TensorDict keys, actors, centralised critics, ``SACLoss`` wiring and the
  NaN guard shared by every algorithm.
* :mod:`.registry`: checkpoint provenance and the policy loader of every algorithm.
* :mod:`.off_policy`: ``MultiAgentSAC``, the SAC learner MADAC and MASAC share.
* :mod:`.discriminator`: the DAC discriminator (centralised / per AUV), its loss with gradient
  penalty, the policy reward, the absorbing states and their weight in a batch.
* :mod:`.madac`: MADAC / MAIDAC. :mod:`.masac`: MASAC. :mod:`.gail`: GAIL + PPO. :mod:`.bc`:
  behaviour cloning. :mod:`.dagger`: DAgger, BC on the learner's own states labelled online by the
  expert. :mod:`.cql`: CQL. :mod:`.maigdt`: MAIGDT, with :mod:`.maigdt_policy` (its policy in the
  batched env) and :mod:`.maigdt_data` (its offline datasets).
* :mod:`.waypoint_sac`: the point-reaching SAC that trains the sim2sim expert's waypoint policy.
"""

from .learner import AgentSpecs, AlgorithmConfig, Learner

__all__ = ["AgentSpecs", "AlgorithmConfig", "Learner"]
