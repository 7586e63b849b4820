"""Finding, validating and compiling scenario YAML files (``conf/scenarios/*.yaml``)."""

from __future__ import annotations

import math
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..config import CONF_DIR, ScenarioConfig
from ..sim.scenario import Scenario, arc_start_offsets, compile_path

__all__ = ["available_scenarios", "load_scenario_config", "build_scenario"]

SCENARIO_DIR = CONF_DIR / "scenarios"


def available_scenarios() -> list[str]:
    """Ids of the scenarios shipped in ``conf/scenarios`` (file stems)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario_config(scenario) -> ScenarioConfig:
    """A validated :class:`ScenarioConfig` from an id (``1``, ``"2ccw"``), a YAML path, a dict
    or an existing config.  Missing fields, unknown keys and wrong types raise ``ValueError``."""
    if isinstance(scenario, (ScenarioConfig, DictConfig, dict)):
        raw, origin = scenario, "the given scenario config"
    else:
        key = str(scenario)
        path = Path(key)
        if not (path.suffix in (".yaml", ".yml") and path.exists()):
            path = SCENARIO_DIR / f"{key}.yaml"
        if not path.exists():
            raise ValueError(
                f"unknown scenario {key!r}; available: {', '.join(available_scenarios())} "
                f"(or a path to a scenario YAML file)"
            )
        raw, origin = OmegaConf.load(path), str(path)
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(ScenarioConfig), raw)
        OmegaConf.to_container(cfg, throw_on_missing=True)
    except OmegaConfBaseException as err:
        msg = str(err).splitlines()[0]
        key = getattr(err, "full_key", None)
        raise ValueError(f"scenario {origin}: {msg}" + (f" (key: {key})" if key else "")) from None
    return cfg


def build_scenario(scenario, n_agents: int, dt: float) -> Scenario:
    """Compile a scenario for ``n_agents`` AUVs; checks geometry and the start positions."""
    cfg = load_scenario_config(scenario)
    name = cfg.name
    obstacles = []
    for k, ob in enumerate(cfg.obstacles):
        if len(ob.center) != 2:
            raise ValueError(f"scenario {name!r}: obstacle {k} center must be [x, y], got {list(ob.center)}")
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
        t_edge = torch.linalg.norm(scen.target_start - obstacles_t[:, :2], dim=-1) - obstacles_t[:, 2]
        if (t_edge <= 0).any():
            raise ValueError(f"scenario {name!r}: the target starts inside an obstacle")
    return scen
