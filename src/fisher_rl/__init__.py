"""fisher_rl: the FISHER framework (sim2sim experts, MADAC, MAIGDT) for multi-AUV target
tracking, on TorchRL.  ``make_env`` is the entry point to the simulator."""

__version__ = "0.1.0"

from .envs import make_env  # noqa: E402

__all__ = ["make_env", "__version__"]
