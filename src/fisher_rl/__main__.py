"""``python -m fisher_rl stage=<name> scenario=<id> ...`` (Hydra; ``-m`` for sweeps)."""

from __future__ import annotations

import os
import sys

import hydra
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from .config import check_root_keys, register_configs
from .data import DatasetError
from .stages import STAGES  # importing the stages stores their schemas

register_configs()


#: the errors that mean a bad input (a value, a file, a config key), not a bug: the CLI prints
#: them as one line, ``error: <message>``, and exits with :data:`EXIT_USER_ERROR`. The project's
#: own kinds are among them: DatasetError (and its FileExistsError / FileNotFoundError kinds),
#: SuiteAccessError and UnsafeFileError (ValueErrors), NonFiniteLossError (a FloatingPointError).
USER_ERRORS = (DatasetError, ValueError, FileNotFoundError, FileExistsError, IsADirectoryError,
               NotADirectoryError, PermissionError, FloatingPointError, OmegaConfBaseException)
EXIT_USER_ERROR = 2
#: set either to 1 for the traceback of such an error instead of its one line
DEBUG_VARIABLES = ("FISHER_RL_DEBUG", "HYDRA_FULL_ERROR")


def _one_line(err: BaseException) -> str:
    """``err``'s message on one line (OmegaConf's errors add ``full_key`` / ``object_type`` lines)."""
    return "; ".join(line.strip() for line in str(err).splitlines() if line.strip()) or type(err).__name__


@hydra.main(config_path="pkg://fisher_rl.conf", config_name="config", version_base=None)
def main(cfg: DictConfig):
    """Run the stage that ``stage=<name>`` chose (its settings are ``cfg.<name>``). An error of :data:`USER_ERRORS` ends the run with one line on stderr and
    exit code 2, no traceback; ``FISHER_RL_DEBUG=1`` (or Hydra's ``HYDRA_FULL_ERROR=1``) shows it."""
    name = cfg.stage
    if name not in STAGES:
        raise SystemExit(f"unknown stage {name!r}; available: {', '.join(sorted(STAGES))}")
    try:
        check_root_keys(cfg, STAGES)
        return STAGES[name](cfg)
    except USER_ERRORS as err:
        if any(os.environ.get(v, "") not in ("", "0") for v in DEBUG_VARIABLES):
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None


def _flags_first(argv: list[str]) -> list[str]:
    """Let ``-m``/``--multirun`` stand anywhere (``stage=madac scenario=1 -m n_experts=1,5,10``):
    Hydra's argparse only accepts flags before the first override."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    rest = [a for a in argv[1:] if a not in ("-m", "--multirun")]
    return [argv[0], *flags, *rest]


if __name__ == "__main__":
    sys.argv = _flags_first(sys.argv)
    main()
