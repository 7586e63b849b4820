"""Stages: thin programs that read the config, build env/algo/data, run, write artefacts.

``STAGES`` maps ``stage.name`` to the function that runs it; each stage module also stores
its config schema (``conf/stage/<name>.yaml`` points at it) when imported.
"""

from __future__ import annotations

from .rollout import run_rollout

STAGES = {
    "rollout": run_rollout,
}

__all__ = ["STAGES"]
