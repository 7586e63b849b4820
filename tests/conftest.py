"""Shared helpers for the simulator / environment tests (no autouse fixtures)."""

from __future__ import annotations

import copy

import pytest


def _scenario_dict(
    *,
    name: str = "tiny",
    obstacles=(),
    start=(0.0, 0.0),
    heading_deg: float = 0.0,
    speed: float = 1.2,
    path=({"kind": "line", "length": 200.0},),
    offsets=None,
    start_heading_deg: float = 0.0,
    max_steps=None,
) -> dict:
    """A scenario as a plain dict (what ``conf/scenario/*.yaml`` holds)."""
    d = {
        "name": name,
        "obstacles": [{"center": list(c), "radius": float(r)} for (*c, r) in obstacles],
        "target": {
            "start": list(start),
            "heading_deg": heading_deg,
            "speed": speed,
            "path": [dict(seg) for seg in path],
        },
        "start": {"heading_deg": start_heading_deg},
    }
    if offsets is not None:
        d["start"]["offsets"] = [list(o) for o in offsets]
    if max_steps is not None:
        d["max_steps"] = max_steps
    return copy.deepcopy(d)


@pytest.fixture
def scenario_dict():
    """Factory: ``scenario_dict(obstacles=[(x, y, r)], offsets=[[dx, dy], ...], ...)``."""
    return _scenario_dict
