"""Indicator tables: per-episode values to mean +- std, formatted for terminals and files."""

from __future__ import annotations

import math

import torch

from ..envs.metrics import INDICATORS

__all__ = ["summarize", "format_table", "LABELS"]

LABELS = {
    "min_distance_mean": ("E(min-distance)", "m"),
    "min_distance_std": ("Std(min-distance)", "m"),
    "consistency_mean": ("E(consistency)", "m"),
    "consistency_std": ("Std(consistency)", "m"),
    "min_obstacle_distance": ("Min(obstacle distance)", "m"),
    "danger_time": ("Danger time", "s"),
    "algebraic_connectivity": ("Algebraic connectivity", ""),
    "return": ("Return (env reward)", ""),
    "terminated": ("Terminated fraction", ""),
    "episode_length": ("Episode length", "s"),
}


def summarize(ind: dict[str, torch.Tensor]) -> dict[str, tuple[float, float]]:
    """``{name: (mean, std)}`` over episodes (population std; inf-safe)."""
    out = {}
    for k, v in ind.items():
        v = v.double().flatten()
        if torch.isinf(v).all():
            out[k] = (math.inf, 0.0)
        else:
            out[k] = (float(v.mean()), float(v.std(correction=0)) if v.numel() > 1 else 0.0)
    return out


def format_table(summary: dict[str, tuple[float, float]], title: str = "") -> str:
    keys = [*INDICATORS] + [k for k in summary if k not in INDICATORS]
    lines = [title] if title else []
    width = max(len(LABELS.get(k, (k,))[0]) for k in keys if k in summary)
    for k in keys:
        if k not in summary:
            continue
        label, unit = LABELS.get(k, (k, ""))
        m, s = summary[k]
        val = "inf (no obstacle)" if math.isinf(m) else f"{m:8.2f} ± {s:.2f} {unit}"
        lines.append(f"  {label:<{width}}  {val}")
    return "\n".join(lines)
