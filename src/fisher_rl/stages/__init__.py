"""Stages: thin programs that read the config, build env/algo/data, run, write artefacts.

Every module of this package registers its stage when imported
(:func:`~fisher_rl.stages.registry.register_stage`); importing the package imports them all, then
the modules of the ``fisher_rl.stages`` entry-point group. ``STAGES`` maps each ``stage=<name>`` to
the function that runs it, ``LEARNERS`` each training stage to the algorithms it trains.
"""

from __future__ import annotations

import importlib
import pkgutil

from .registry import LEARNERS, STAGES, load_plugins, register_stage

_SUPPORT = {"common", "registry", "training"}  # modules that hold no stage of their own

for _info in pkgutil.iter_modules(__path__):
    if _info.name not in _SUPPORT:
        importlib.import_module(f"{__name__}.{_info.name}")
load_plugins()

__all__ = ["STAGES", "LEARNERS", "register_stage"]
