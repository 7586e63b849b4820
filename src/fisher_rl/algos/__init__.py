"""Learning algorithms, one module each, built from TorchRL losses and modules.

* :mod:`.common`: actors, centralised critics, ``SACLoss`` wiring, replay buffer,
  checkpoints and the per-episode logger shared by every algorithm.
* :mod:`.discriminator`: the DAC discriminator (centralised / per AUV), its loss with
  gradient penalty, the policy reward and the absorbing-state wrapping.
* :mod:`.madac`: MADAC / MAIDAC (``MADACConfig``, ``MADAC``, ``train_madac``).
"""

from .discriminator import Discriminator, absorbing_transitions, discriminator_loss, policy_reward
from .madac import MADAC, MADACConfig, train_madac

__all__ = [
    "Discriminator", "MADAC", "MADACConfig", "absorbing_transitions", "discriminator_loss", "policy_reward",
    "train_madac",
]
