"""fisher_rl: the FISHER framework (sim2sim experts, MADAC, MAIGDT) for multi-AUV target
tracking, on TorchRL.  ``make_env`` is the entry point to the simulator; importing the
package also registers the Gymnasium id ``fisher_rl/Tracking-v0`` (and its batched vector env).
``pettingzoo_env`` (the PettingZoo ``ParallelEnv``) is imported on first use, so the package
works without the optional ``pettingzoo`` extra."""

__version__ = "0.1.0"

from .envs import make_env  # noqa: E402
from .envs.gym_env import register_gymnasium  # noqa: E402

register_gymnasium()

__all__ = ["make_env", "pettingzoo_env", "__version__"]


def __getattr__(name: str):
    if name == "pettingzoo_env":
        from .envs.pettingzoo_env import pettingzoo_env

        return pettingzoo_env
    raise AttributeError(f"module 'fisher_rl' has no attribute {name!r}")
