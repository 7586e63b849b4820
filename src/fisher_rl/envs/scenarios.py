"""Compiling a scenario config (``conf/scenarios/*.yaml``, found and validated by
:func:`fisher_rl.config.load_scenario_config`) into the tensors a :class:`TrackingEnv` runs."""

from __future__ import annotations

import math

import torch

from ..config import available_scenarios, load_scenario_config
from ..sim.scenario import Scenario, arc_start_offsets, compile_path

__all__ = ["available_scenarios", "load_scenario_config", "build_scenario"]


def build_scenario(scenario, n_agents: int, dt: float) -> Scenario:
    """Compile a scenario (an id, a YAML path, a dict or a config: a job's ``cfg.scenario_config``)
    for ``n_agents`` AUVs; checks geometry and the start positions."""
    cfg = load_scenario_config(scenario)
    name = cfg.name
    obstacles = []
    for k, ob in enumerate(cfg.obstacles):
        if len(ob.center) != 2:
            raise ValueError(
                f"scenario {name!r}: obstacle {k} center must be [x, y], got {list(ob.center)}"
            )
        if not ob.radius > 0:
            raise ValueError(f"scenario {name!r}: obstacle {k} has non-positive radius {ob.radius}")
        obstacles.append((float(ob.center[0]), float(ob.center[1]), float(ob.radius)))
    obstacles_t = torch.tensor(obstacles, dtype=torch.float32).reshape(-1, 3)
    tgt = cfg.target
    if len(tgt.start) != 2:
        raise ValueError(f"scenario {name!r}: target.start must be [x, y], got {list(tgt.start)}")
    if not tgt.speed > 0:
        raise ValueError(f"scenario {name!r}: target.speed must be > 0, got {tgt.speed}")
    try:
        path = compile_path(tgt.start, tgt.heading_deg, tgt.path)
    except ValueError as err:
        raise ValueError(f"scenario {name!r}: {err}") from None
    st = cfg.start
    if st.offsets is not None and len(st.offsets) == n_agents:
        offsets = torch.tensor([list(o) for o in st.offsets], dtype=torch.float32)
        if offsets.shape != (n_agents, 2):
            raise ValueError(f"scenario {name!r}: start.offsets must be [[dx, dy], ...]")
    else:
        if not st.arc_radius > 0 or not st.spacing > 0:
            raise ValueError(f"scenario {name!r}: start.arc_radius and start.spacing must be > 0")
        offsets = arc_start_offsets(n_agents, st.arc_radius, st.spacing)
    max_steps = cfg.max_steps or int(math.ceil(path.length / (tgt.speed * dt)))
    scen = Scenario(
        name=str(name),
        obstacles=obstacles_t,
        path=path,
        target_speed=float(tgt.speed),
        target_start=torch.tensor([float(v) for v in tgt.start], dtype=torch.float32),
        auv_heading=math.radians(st.heading_deg),
        offsets=offsets,
        max_steps=max_steps,
        explicit_max_steps=cfg.max_steps is not None,
    )
    starts = scen.auv_starts()
    if obstacles_t.numel():
        edge = torch.cdist(starts, obstacles_t[:, :2]) - obstacles_t[:, 2]
        bad = (edge <= 0).nonzero()
        if bad.numel():
            i, k = bad[0].tolist()
            raise ValueError(
                f"scenario {name!r}: AUV {i} starts at {starts[i].tolist()} inside obstacle {k} "
                f"(center {obstacles_t[k, :2].tolist()}, radius {float(obstacles_t[k, 2])})"
            )
        t_edge = (
            torch.linalg.norm(scen.target_start - obstacles_t[:, :2], dim=-1) - obstacles_t[:, 2]
        )
        if (t_edge <= 0).any():
            raise ValueError(f"scenario {name!r}: the target starts inside an obstacle")
    return scen
