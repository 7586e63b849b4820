"""``stage=report path=<sweep dir>``: the evaluation report over every ``evaluation.json`` below
``path`` (Table 2 per (scenario, N), Fig. 7 trajectory panels, training curves); see
:func:`fisher_rl.eval.report.build_report`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from ..eval.report import build_report
from .registry import register_stage

__all__ = ["ReportStageConfig", "run_report"]


@dataclass
class ReportStageConfig:
    out: str | None = None  # default: <path>/report
    group: bool = False  # one table per (scenario, N) instead of refusing a mixed sweep


@register_stage("report", ReportStageConfig, as_config=True)
def run_report(cfg: DictConfig) -> Path:
    if not cfg.path:
        raise ValueError("stage=report needs path=<sweep dir holding evaluation.json files>")
    src = Path(cfg.path)
    out = (
        Path(cfg.report.out) if cfg.report.out else (src if src.is_dir() else src.parent) / "report"
    )
    report = build_report([src], out, group=cfg.report.group)
    text = report.read_text()
    tables = [ln for ln in text.splitlines() if ln.startswith(("## ", "| "))]
    print("\n".join(tables))
    print(f"report: {report}")
    return report
