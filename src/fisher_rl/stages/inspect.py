"""``stage=inspect path=<file>``: what a dataset holds, where it came from, how good it is."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from omegaconf import DictConfig

from ..data import dataset_info, read_dataset
from ..eval.episodes import dataset_indicators
from ..eval.tables import format_table, summarize
from .registry import register_stage

__all__ = ["InspectStageConfig", "run_inspect"]


@dataclass
class InspectStageConfig:
    recover: bool = False  # read the complete episodes of a damaged file


@register_stage("inspect", InspectStageConfig, as_config=True)
def run_inspect(cfg: DictConfig) -> dict:
    if not cfg.path:
        raise ValueError("stage=inspect needs path=<dataset file>")
    info = dataset_info(cfg.path) if not cfg.inspect.recover else None
    td, meta = read_dataset(cfg.path, recover=cfg.inspect.recover, with_metadata=True)
    scen = meta.get("scenario", {})
    lengths = torch.unique_consecutive(td.get("episode"), return_counts=True)[1]
    n_agents = (
        td.get(("agents", "action")).shape[1] if ("agents", "action") in td.keys(True) else "?"
    )
    lines = [
        f"file:      {cfg.path}",
        f"kind:      {meta.get('kind', '?')}",
        f"scenario:  {scen.get('name', '?')}  ({len(scen.get('obstacles', []))} obstacle(s))",
        f"episodes:  {len(lengths)}   steps: {td.shape[0]}   agents: {n_agents}",
        f"lengths:   min {int(lengths.min())}, mean {float(lengths.float().mean()):.1f}, max "
        f"{int(lengths.max())} steps",
        f"provenance: fisher_rl {info.code_version if info else '?'} (git "
        f"{info.git_hash[:10] if info else '?'}), seed {meta.get('seed', '?')}, schema "
        f"v{info.schema_version if info else '?'}",
    ]
    if info is not None:
        lines.append(
            f"size:      {info.file_bytes / 1e6:.2f} MB on disk, {info.decoded_bytes / 1e6:.2f} MB "
            f"decoded ({info.compression})"
        )
    print("\n".join(lines))
    obstacles = torch.tensor(scen.get("obstacles", []), dtype=torch.float32).reshape(-1, 3)
    summary = summarize(dataset_indicators(td, obstacles, float(meta.get("dt", 0.08))))
    print(format_table(summary, "indicators of the recorded episodes (mean ± std over episodes):"))
    if "normalisation" in meta:
        for s, c in meta["normalisation"].items():
            print(
                f"  normalisation[{s}]: expert return {c['expert']:.1f}, random "
                f"return {c['random']:.1f}"
            )
    return summary
