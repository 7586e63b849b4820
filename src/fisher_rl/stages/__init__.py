"""Stages: thin programs that read the config, build env/algo/data, run, write artefacts.

``STAGES`` maps ``stage.name`` to the function that runs it.
"""

from __future__ import annotations

from .rollout import run_rollout

STAGES = {"rollout": run_rollout}

__all__ = ["STAGES"]
