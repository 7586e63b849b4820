"""``python -m fisher_rl stage=<name> scenario=<id> ...`` (Hydra; ``-m`` for sweeps)."""

from __future__ import annotations

import os
import sys

import hydra
from hydra.errors import CompactHydraException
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
USER_ERRORS = (
    DatasetError,
    ValueError,
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
    FloatingPointError,
    OmegaConfBaseException,
)
EXIT_USER_ERROR = 2
#: set to 1 for the traceback of such an error instead of its one line; Hydra's own
#: ``HYDRA_FULL_ERROR=1`` asks for the same (:func:`cli` passes it on as this one)
DEBUG_VARIABLE = "FISHER_RL_DEBUG"


def _asked(variable: str) -> bool:
    return os.environ.get(variable, "") not in ("", "0")


def _one_line(err: BaseException) -> str:
    """``err``'s message on one line: OmegaConf's errors add ``full_key`` / ``object_type`` lines,
    Hydra's list the options of a missing config one per indented line after a ``...:`` line."""
    parts: list[str] = []
    listing = False
    for raw in str(err).splitlines():
        line = raw.strip()
        if not line:
            continue
        if listing and raw[:1].isspace():
            parts[-1] += (" " if parts[-1].endswith(":") else ", ") + line
            continue
        listing = line.endswith(":")
        parts.append(line[:-1] if line.endswith(".") else line)
    return "; ".join(parts) or type(err).__name__


@hydra.main(config_path="pkg://fisher_rl.conf", config_name="config", version_base=None)
def main(cfg: DictConfig):
    """Run the stage that ``stage=<name>`` chose (its settings are ``cfg.<name>``). An error of
    :data:`USER_ERRORS` ends the run with one line on stderr and exit code 2, no traceback;
    ``FISHER_RL_DEBUG=1`` (or Hydra's ``HYDRA_FULL_ERROR=1``) shows it."""
    name = cfg.stage
    try:
        if name not in STAGES:
            raise ValueError(f"unknown stage {name!r}; available: {', '.join(sorted(STAGES))}")
        check_root_keys(cfg, STAGES)
        return STAGES[name](cfg)
    except USER_ERRORS as err:
        if _asked(DEBUG_VARIABLE):
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None


def _flags_first(argv: list[str]) -> list[str]:
    """Let ``-m``/``--multirun`` stand anywhere (``stage=madac scenario=1 -m n_experts=1,5,10``):
    Hydra's argparse only accepts flags before the first override."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    rest = [a for a in argv[1:] if a not in ("-m", "--multirun")]
    return [argv[0], *flags, *rest]


def _raised_by_hydra(err: BaseException) -> bool:
    """Whether ``err`` was raised in Hydra's own code (its command-line checks), not in a stage."""
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and tb.tb_frame.f_globals.get("__name__", "").split(".")[0] == "hydra"


def cli() -> None:
    """The command line: :func:`main` under Hydra, whose own errors (an override of a key that is
    not there, a value of the wrong type, a config group option that does not exist, a syntax
    error, flags that exclude each other such as ``-m`` with ``--cfg``) end, like the stages' bad
    inputs, as one ``error:`` line and exit code 2. Hydra prints
    those itself over several lines unless ``HYDRA_FULL_ERROR=1``, so that is set while it runs and
    the user's wish for tracebacks is carried by :data:`DEBUG_VARIABLE` (sweep jobs inherit both).
    The environment and ``sys.argv`` are as they were once it returns or raises."""
    saved = {var: os.environ.get(var) for var in ("HYDRA_FULL_ERROR", DEBUG_VARIABLE)}
    argv = sys.argv
    if _asked("HYDRA_FULL_ERROR"):
        os.environ[DEBUG_VARIABLE] = "1"
    debug = _asked(DEBUG_VARIABLE)
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises its composition errors to here
    sys.argv = _flags_first(sys.argv)
    try:
        main()
    except CompactHydraException as err:
        if debug:
            raise
        message = _one_line(err).split("; Config search path:")[0]  # the search path: Hydra's own
        override = getattr(err, "override", None)  # a syntax error's message does not name it
        if override and override not in message:
            message = f"override {override!r}: {message}"
        cause = err.__cause__
        if isinstance(cause, OmegaConfBaseException):
            message += f"; {_one_line(cause)}"
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
    except ValueError as err:  # Hydra's own refusal of its flags, e.g. -m with --cfg
        if debug or not _raised_by_hydra(err):
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
    finally:
        sys.argv = argv
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


if __name__ == "__main__":
    cli()
