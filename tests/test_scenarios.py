"""Scenario YAML files, path compilation, start positions and input validation."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from fisher_rl.config import SCENARIO_DIR, ScenarioConfig
from fisher_rl.envs.scenarios import (
    available_scenarios,
    build_scenario,
    load_scenario_config,
)
from fisher_rl.sim.scenario import arc_start_offsets, compile_path
from fisher_rl.sim.sonar import detection_radius

DT = 0.08
R_C = detection_radius()
SHIPPED = ["1", "2", "2ccw", "3", "4", "4r8"]


def test_available_scenarios():
    assert available_scenarios() == SHIPPED
    assert sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")) == SHIPPED


@pytest.mark.parametrize("sid", SHIPPED)
def test_every_yaml_loads_and_compiles(sid):
    cfg = load_scenario_config(sid)
    assert str(cfg.name) == sid
    scen = build_scenario(sid, 2, DT)
    assert scen.name == sid
    assert scen.target_speed == pytest.approx(1.2)
    assert scen.obstacles.shape[-1] == 3
    # default episode length: the path's duration at nominal speed
    assert scen.max_steps == math.ceil(scen.path.length / (1.2 * DT))
    # the path is continuous (samples are one arclength step apart) and starts at target.start
    xy = scen.path.sample(2001)
    step = torch.linalg.vector_norm(xy.diff(dim=0), dim=-1)
    assert float(step.max()) <= scen.path.length / 2000 * 1.001
    assert xy[0].tolist() == pytest.approx(scen.target_start.tolist(), abs=1e-5)
    # the target never comes closer than d_safe = 8 m to an obstacle edge
    if scen.obstacles.numel():
        edge = torch.cdist(xy, scen.obstacles[:, :2]) - scen.obstacles[:, 2]
        assert float(edge.min()) >= 8.0 - 1e-3
    # ids given as int work too
    if sid.isdigit():
        assert build_scenario(int(sid), 2, DT).path.length == scen.path.length


@pytest.mark.parametrize(
    "sid, end, tol, length",
    [
        ("1", (86.0, -6.0), 0.1, None),
        ("2", (-54.0, -20.0), 1e-3, 41 + 20 * math.pi + 54),
        ("2ccw", (-54.0, 20.0), 1e-3, 41 + 20 * math.pi + 54),
        ("3", (-61.0, 0.0), 1e-3, 41 + 18 * math.pi + 61),
        ("4", (-1.0, 73.0), 0.1, 41 + 18 * 1.5 * math.pi + 20 + 30 * math.radians(33) + 22.24),
    ],
)
def test_path_end_points(sid, end, tol, length):
    scen = build_scenario(sid, 2, DT)
    p_end, _ = scen.path.pose_at(torch.tensor(scen.path.length))
    assert p_end.tolist() == pytest.approx(list(end), abs=tol)
    if length is not None:
        assert scen.path.length == pytest.approx(length, rel=1e-9)
    # past the end the pose is clamped
    p_past, _ = scen.path.pose_at(torch.tensor(scen.path.length + 50.0))
    assert torch.allclose(p_past, p_end)


def test_scenario2_path_by_hand():
    scen = build_scenario("2", 2, DT)
    s = torch.tensor(
        [0.0, 20.5, 41.0, 41 + 10 * math.pi, 41 + 20 * math.pi, 41 + 20 * math.pi + 27]
    )
    pos, head = scen.path.pose_at(s)
    exp_pos = [(-41, 20), (-20.5, 20), (0, 20), (20, 0), (0, -20), (-27, -20)]
    exp_head = [0.0, 0.0, 0.0, -math.pi / 2, -math.pi, -math.pi]
    assert torch.allclose(pos, torch.tensor(exp_pos, dtype=torch.float32), atol=1e-4)
    assert head.tolist() == pytest.approx(exp_head, abs=1e-5)
    # the clockwise half circle keeps radius 20 about the obstacle at the origin
    arc = scen.path.pose_at(torch.linspace(41.0, 41 + 20 * math.pi, 50))[0]
    assert torch.allclose(torch.linalg.vector_norm(arc, dim=-1), torch.full((50,), 20.0), atol=1e-4)


def test_scenarios_3_and_4_circle_the_upper_obstacle():
    for sid, turn in (("3", math.pi), ("4", 1.5 * math.pi)):
        scen = build_scenario(sid, 2, DT)
        s = torch.linspace(41.0, 41.0 + 18 * turn, 60)
        arc, _ = scen.path.pose_at(s)
        r = torch.linalg.vector_norm(arc - torch.tensor([0.0, 18.0]), dim=-1)
        assert torch.allclose(r, torch.full_like(r, 18.0), atol=1e-3)
    # scenario 3 leaves along y = 0, between the two obstacles
    scen = build_scenario("3", 2, DT)
    tail, _ = scen.path.pose_at(torch.linspace(41 + 18 * math.pi, scen.path.length, 30))
    assert torch.allclose(tail[:, 1], torch.zeros(30), atol=1e-4)


def test_2ccw_is_the_mirror_of_2():
    cw, ccw = build_scenario("2", 2, DT), build_scenario("2ccw", 2, DT)
    assert ccw.path.length == pytest.approx(cw.path.length)
    a, b = cw.path.sample(500), ccw.path.sample(500)
    assert torch.allclose(b, a * torch.tensor([1.0, -1.0]), atol=1e-4)
    assert torch.allclose(ccw.obstacles, cw.obstacles * torch.tensor([1.0, -1.0, 1.0]))
    # start positions mirror as a set
    sa = sorted(
        map(tuple, (cw.auv_starts() * torch.tensor([1.0, -1.0])).round(decimals=3).tolist())
    )
    sb = sorted(map(tuple, ccw.auv_starts().round(decimals=3).tolist()))
    assert torch.allclose(torch.tensor(sa), torch.tensor(sb), atol=1e-3)


# --------------------------------------------------------------------------- starts
@pytest.mark.parametrize("sid", SHIPPED)
def test_default_two_auv_start_is_paper_offsets(sid):
    scen = build_scenario(sid, 2, DT)
    starts = scen.auv_starts()
    rel = (starts - scen.target_start).tolist()
    rel = torch.tensor(sorted(rel, key=lambda p: p[1]))
    assert torch.allclose(rel, torch.tensor([[-20.0, -8.0], [-20.0, 8.0]]), atol=1e-4)
    assert scen.auv_heading == 0.0  # all facing +x


def test_agent_zero_starts_on_the_positive_y_side():
    """``arc_start_offsets`` documents "agent 0 on the +y side, like the paper's first AUV"
    (paper: AUVs at (-20, 8) and (-20, -8), in that order)."""
    off = arc_start_offsets(2, math.hypot(20, 8), 16.0)
    assert off[0].tolist() == pytest.approx([-20.0, 8.0], abs=1e-4)
    assert off[1].tolist() == pytest.approx([-20.0, -8.0], abs=1e-4)


@pytest.mark.parametrize("sid", SHIPPED)
@pytest.mark.parametrize("n", [3, 4])
def test_default_starts_for_more_auvs_spread_within_detection(sid, n):
    scen = build_scenario(sid, n, DT)
    starts = scen.auv_starts()
    assert starts.shape == (n, 2)
    d = torch.cdist(starts, starts) + torch.eye(n) * 1e9
    assert float(d.min()) >= 16.0 - 1e-3  # chord spacing 16 m between neighbours
    neighbours = torch.stack([d[i, i + 1] for i in range(n - 1)])
    assert torch.allclose(neighbours, torch.full((n - 1,), 16.0), atol=1e-3)
    to_target = torch.linalg.vector_norm(starts - scen.target_start, dim=-1)
    assert bool((to_target < R_C).all())
    assert torch.allclose(to_target, torch.full((n,), math.hypot(20, 8)), atol=1e-3)
    rel = starts - scen.target_start
    assert bool((rel[:, 0] < 0).all())  # behind the target
    assert float(rel[:, 1].sum()) == pytest.approx(0.0, abs=1e-3)  # symmetric about its track


def test_starts_rotate_with_the_target_heading_and_explicit_offsets(scenario_dict):
    scen = build_scenario(scenario_dict(start=(3.0, 4.0), heading_deg=90.0), 2, DT)
    rel = (scen.auv_starts() - torch.tensor([3.0, 4.0])).tolist()
    # (-20, +-8) in a frame facing +y is (-+8, -20) in the world
    assert torch.allclose(
        torch.tensor(sorted(rel)), torch.tensor([[-8.0, -20.0], [8.0, -20.0]]), atol=1e-4
    )
    offsets = [[-10.0, 1.0], [-12.0, -3.0], [-5.0, 7.0]]
    d = scenario_dict(offsets=offsets)
    scen3 = build_scenario(d, 3, DT)
    assert torch.allclose(scen3.auv_starts(), torch.tensor(offsets))
    # offsets of the wrong length fall back to the default arc
    scen2 = build_scenario(d, 2, DT)
    assert torch.allclose(scen2.offsets, arc_start_offsets(2, 21.540659, 16.0))


def test_config_inputs_round_trip(tmp_path, scenario_dict):
    d = scenario_dict(
        obstacles=[(30.0, 5.0, 4.0)],
        path=[{"kind": "line", "length": 10.0}, {"kind": "arc", "radius": 5.0, "angle_deg": 90.0}],
    )
    f = tmp_path / "mine.yaml"
    OmegaConf.save(OmegaConf.create(d), f)
    a = build_scenario(d, 2, DT)
    b = build_scenario(str(f), 2, DT)
    c = build_scenario(OmegaConf.to_object(load_scenario_config(d)), 2, DT)
    assert isinstance(OmegaConf.to_object(load_scenario_config(d)), ScenarioConfig)
    for other in (b, c):
        assert torch.equal(a.obstacles, other.obstacles)
        assert torch.equal(a.path.sample(50), other.path.sample(50))
        assert torch.equal(a.auv_starts(), other.auv_starts())
    # hand value: line 10 then a left quarter turn of radius 5 ends at (15, 5) facing +y
    end, h = a.path.pose_at(torch.tensor(a.path.length))
    assert end.tolist() == pytest.approx([15.0, 5.0], abs=1e-5)
    assert float(h) == pytest.approx(math.pi / 2, abs=1e-6)
    assert a.max_steps == math.ceil((10 + 2.5 * math.pi) / (1.2 * DT))


def test_explicit_max_steps(scenario_dict):
    assert build_scenario(scenario_dict(max_steps=17), 2, DT).max_steps == 17


# --------------------------------------------------------------------------- errors
def test_unknown_id_lists_available():
    with pytest.raises(
        ValueError, match=r"unknown scenario 'nope'; available: 1, 2, 2ccw, 3, 4, 4r8"
    ):
        load_scenario_config("nope")
    with pytest.raises(ValueError, match=r"unknown scenario '7'"):
        build_scenario(7, 2, DT)


def test_yaml_with_missing_fields(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("name: broken\nobstacles: []\n")
    with pytest.raises(ValueError, match=r"broken\.yaml.*Missing mandatory value: target"):
        build_scenario(str(f), 2, DT)
    f.write_text("name: broken\ntarget:\n  start: [0.0, 0.0]\n")
    with pytest.raises(ValueError, match=r"Missing mandatory value.*target\.path"):
        load_scenario_config(str(f))
    f.write_text(
        "name: broken\nobstacles:\n  - {center: [0, 0]}\n"
        "target: {start: [9, 9], path: [{kind: line, length: 5}]}\n"
    )
    with pytest.raises(ValueError, match=r"obstacles\[0\]\.radius|radius"):
        load_scenario_config(str(f))


def test_unknown_key_and_wrong_type(scenario_dict):
    d = scenario_dict()
    d["bogus"] = 1
    with pytest.raises(ValueError, match="bogus"):
        load_scenario_config(d)
    d = scenario_dict(speed="fast")
    with pytest.raises(ValueError, match=r"target\.speed"):
        load_scenario_config(d)


def test_negative_obstacle_radius(scenario_dict):
    d = scenario_dict(obstacles=[(50.0, 50.0, 3.0), (30.0, 0.0, -3.0)])
    with pytest.raises(ValueError, match=r"scenario 'tiny': obstacle 1 has non-positive radius -3"):
        build_scenario(d, 2, DT)


def test_obstacle_center_must_be_xy(scenario_dict):
    d = scenario_dict(obstacles=[(50.0, 50.0, 1.0, 3.0)])
    with pytest.raises(ValueError, match=r"obstacle 0 center must be \[x, y\]"):
        build_scenario(d, 2, DT)


def test_start_inside_an_obstacle(scenario_dict):
    # default N = 2 starts are (-20, -8) and (-20, 8) from a target at the origin
    d = scenario_dict(obstacles=[(100.0, 0.0, 2.0), (-20.0, 8.5, 2.0)])
    with pytest.raises(ValueError, match=r"AUV \d starts at .* inside obstacle 1"):
        build_scenario(d, 2, DT)
    d = scenario_dict(obstacles=[(1.0, 0.0, 2.0)])
    with pytest.raises(ValueError, match="target starts inside an obstacle"):
        build_scenario(d, 2, DT)


@pytest.mark.parametrize(
    "path, match",
    [
        (
            [{"kind": "line", "length": 5.0}, {"kind": "spiral"}],
            r"path segment 1: unknown kind 'spiral'",
        ),
        ([{"kind": "line", "length": 0.0}], r"path segment 0: a line needs length > 0"),
        ([{"kind": "line"}], r"path segment 0: a line needs length > 0"),
        (
            [{"kind": "arc", "radius": 0.0, "angle_deg": 90.0}],
            r"path segment 0: an arc needs radius > 0",
        ),
        (
            [{"kind": "arc", "radius": 5.0, "angle_deg": 0.0}],
            r"path segment 0: an arc needs a non-zero angle_deg",
        ),
        ([], r"scenario target path has no segments"),
    ],
)
def test_bad_path_segments(scenario_dict, path, match):
    with pytest.raises(ValueError, match=r"scenario 'tiny': " + match):
        build_scenario(scenario_dict(path=path), 2, DT)


def test_bad_target(scenario_dict):
    with pytest.raises(ValueError, match=r"target\.speed must be > 0"):
        build_scenario(scenario_dict(speed=0.0), 2, DT)
    with pytest.raises(ValueError, match=r"target\.start must be \[x, y\]"):
        build_scenario(scenario_dict(start=(0.0, 0.0, 1.0)), 2, DT)


def test_compile_path_curvature_signs():
    from types import SimpleNamespace as S

    p = compile_path([0.0, 0.0], 0.0, [S(kind="arc", radius=10.0, angle_deg=-90.0, length=None)])
    assert float(p.curvature[0]) == pytest.approx(-0.1)
    end, h = p.pose_at(torch.tensor(p.length))
    assert end.tolist() == pytest.approx([10.0, -10.0], abs=1e-5)  # clockwise = right turn
    assert float(h) == pytest.approx(-math.pi / 2)
