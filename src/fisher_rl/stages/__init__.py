"""Stages: thin programs that read the config, build env/algo/data, run, write artefacts.

``STAGES`` maps ``stage.name`` to the function that runs it; each stage module also stores
its config schema (``conf/stage/<name>.yaml`` points at it) when imported.
"""

from __future__ import annotations

from .cql import run_cql
from .dataset import run_dataset
from .evaluate import run_evaluate
from .expert import run_expert
from .gail import run_gail
from .inspect import run_inspect
from .madac import run_madac
from .maigdt import run_maigdt
from .masac import run_masac
from .pipeline import run_pipeline
from .report import run_report
from .rollout import run_rollout
from .waypoint import run_waypoint

STAGES = {
    "pipeline": run_pipeline,
    "rollout": run_rollout,
    "waypoint": run_waypoint,
    "expert": run_expert,
    "inspect": run_inspect,
    "madac": run_madac,
    "gail": run_gail,
    "masac": run_masac,
    "dataset": run_dataset,
    "evaluate": run_evaluate,
    "report": run_report,
    "cql": run_cql,
    "maigdt": run_maigdt,
}

__all__ = ["STAGES"]
