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


@pytest.fixture
def run_cli(tmp_path, monkeypatch, capsys):
    """``python -m fisher_rl`` in this process (:func:`fisher_rl.__main__.cli`), from ``tmp_path``:
    ``run_cli(*argv, **env) -> (code, stdout, stderr lines)``. ``code`` is 0 when it returns, the
    exit code of a ``SystemExit``, else the exception itself (raised in debug mode). The
    environment variables it sets, and those ``cli`` sets, are undone after the test."""
    import sys

    from fisher_rl.__main__ import cli

    for var in ("FISHER_RL_DEBUG", "HYDRA_FULL_ERROR"):
        monkeypatch.setenv(var, "0")  # recorded (delenv records nothing for an absent variable)
        monkeypatch.delenv(var)
    monkeypatch.chdir(tmp_path)

    def run(*argv, **env):
        for var, value in env.items():
            monkeypatch.setenv(var, value)
        monkeypatch.setattr(sys, "argv", ["fisher_rl", *argv])
        try:
            cli()
            code = 0
        except SystemExit as exc:
            code = exc.code
        except Exception as exc:  # noqa: BLE001 - returned for the test to check
            code = exc
        out = capsys.readouterr()
        return code, out.out, out.err.strip().splitlines()

    return run
