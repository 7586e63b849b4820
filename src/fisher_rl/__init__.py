"""fisher_rl: the FISHER framework (sim2sim experts, MADAC, MAIGDT) for multi-AUV target
tracking, on TorchRL.  ``make_env`` is the entry point to the simulator; importing the
package also registers the Gymnasium id ``fisher_rl/Tracking-v0``."""

__version__ = "0.1.0"

from .envs import make_env  # noqa: E402
from .envs.gym_env import register_gymnasium  # noqa: E402

register_gymnasium()

__all__ = ["make_env", "__version__"]
