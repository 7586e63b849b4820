"""The per-AUV observation of eq. 10 and the shared world geometry."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from fisher_rl.envs import make_env
from fisher_rl.envs.geometry import others_index, world_geometry
from fisher_rl.envs.observation import build_observation, observation_size
from fisher_rl.envs.scenarios import load_scenario_config
from fisher_rl.sim.sonar import (
    SonarParams,
    active_echo_margin,
    communication_range,
    detection_radius,
)

SONAR = SonarParams()
R_C = detection_radius()
R_COMM = communication_range()


def _obs(pos, heading, auv_vel, target, target_vel, obstacles, n_o=2, mask=True, noise=None):
    pos = torch.as_tensor(pos, dtype=torch.float32)
    n = pos.shape[-2]
    geo = world_geometry(
        pos,
        torch.as_tensor(target, dtype=torch.float32),
        torch.as_tensor(obstacles, dtype=torch.float32).reshape(-1, 3),
    )
    return build_observation(
        geo,
        torch.as_tensor(heading, dtype=torch.float32),
        torch.as_tensor(auv_vel, dtype=torch.float32),
        torch.as_tensor(target_vel, dtype=torch.float32),
        others_index(n),
        sonar=SONAR,
        detection_radius=R_C,
        comm_range=R_COMM,
        n_obstacles_observed=n_o,
        mask_undetected_target=mask,
        noise=noise,
    )


def _em(d):
    return active_echo_margin(max(d, 1.0))


# --------------------------------------------------------------------------- geometry
def test_others_index():
    assert others_index(2).tolist() == [[1], [0]]
    assert others_index(4).tolist() == [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]


def test_world_geometry_by_hand():
    pos = torch.tensor([[[0.0, 0.0], [3.0, 4.0]]])
    geo = world_geometry(pos, torch.tensor([[6.0, 8.0]]), torch.tensor([[0.0, 10.0, 2.0]]))
    assert geo.rel_target.tolist() == [[[6.0, 8.0], [3.0, 4.0]]]
    assert geo.d_target.tolist() == [[10.0, 5.0]]
    assert geo.rel_others[0, 0, 0].tolist() == [3.0, 4.0] and geo.rel_others[0, 1, 0].tolist() == [
        -3.0,
        -4.0,
    ]
    assert geo.d_others.tolist() == [[[5.0], [5.0]]]
    assert geo.rel_obstacle[0, :, 0].tolist() == [[0.0, 10.0], [-3.0, 6.0]]
    assert geo.d_obstacle[0, :, 0].tolist() == pytest.approx([8.0, math.hypot(3, 6) - 2.0])
    inside = world_geometry(pos, torch.tensor([[6.0, 8.0]]), torch.tensor([[0.5, 0.0, 1.0]]))
    assert float(inside.d_obstacle[0, 0, 0]) == pytest.approx(-0.5)  # negative inside


# --------------------------------------------------------------------------- layout
def test_observation_size():
    assert observation_size(2, 2) == 12
    assert observation_size(4, 2) == 4 + 12 + 4
    assert observation_size(3, 0) == 12


def test_layout_and_body_frame_by_hand():
    """AUV 0 at the origin facing +y (90 deg), AUV 1 at (5, 0) facing +x, target at (0, 10)."""
    obstacles = [(0.0, -20.0, 2.0), (100.0, 100.0, 1.0)]
    obs = _obs(
        pos=[[[0.0, 0.0], [5.0, 0.0]]],
        heading=[[math.pi / 2, 0.0]],
        auv_vel=[[[0.0, 1.0], [2.0, 0.0]]],
        target=[[0.0, 10.0]],
        target_vel=[[1.0, 0.0]],
        obstacles=obstacles,
    )
    assert obs.shape == (1, 2, 12)
    em0 = _em(18.0)  # AUV 0 to obstacle 0's edge
    em1 = _em(math.hypot(5, 20) - 2.0)
    u1 = [-5 / math.hypot(5, 20), -20 / math.hypot(5, 20)]
    exp0 = [
        10.0,
        0.0,  # target 10 m dead ahead
        -1.0,
        -1.0,  # target velocity (1,0) - (0,1) = (1,-1) world: 1 m/s back, 1 m/s right
        0.0,
        -5.0,  # AUV 1 is 5 m to the right
        -1.0,
        -2.0,  # its relative velocity (2,-1) world
        -em0,
        0.0,  # obstacle 0 straight behind
        0.0,
        0.0,  # obstacle 1 out of range
    ]
    exp1 = [-5.0, 10.0, -1.0, 0.0, -5.0, 0.0, -2.0, 1.0, em1 * u1[0], em1 * u1[1], 0.0, 0.0]
    assert obs[0, 0].tolist() == pytest.approx(exp0, abs=1e-4)
    assert obs[0, 1].tolist() == pytest.approx(exp1, abs=1e-4)
    assert em0 > 0 and em1 > 0


def test_other_auvs_in_index_order():
    """N = 3: agent i lists the others j != i in index order, (pos, vel) per AUV."""
    pos = [[[0.0, 0.0], [1.0, 2.0], [3.0, 4.0]]]
    vel = [[[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]]]
    obs = _obs(pos, [[0.0, 0.0, 0.0]], vel, [[0.0, 5.0]], [[0.0, 0.0]], [], n_o=0)
    assert obs.shape == (1, 3, 4 + 8)
    assert obs[0, 0, 4:].tolist() == pytest.approx([1, 2, 0.5, 0, 3, 4, 0, 0.5])
    assert obs[0, 1, 4:].tolist() == pytest.approx([-1, -2, -0.5, 0, 2, 2, -0.5, 0.5])
    assert obs[0, 2, 4:].tolist() == pytest.approx([-3, -4, 0, -0.5, -2, -2, 0.5, -0.5])


def test_undetected_target_is_zeroed():
    args = dict(
        pos=[[[0.0, 0.0], [0.0, 40.0]]],
        heading=[[0.3, -1.0]],
        auv_vel=[[[1.0, 0.0], [0.0, 1.0]]],
        target=[[R_C + 0.05, 0.0]],
        target_vel=[[1.0, 1.0]],
        obstacles=[],
    )
    obs = _obs(**args)
    assert obs[0, 0, :4].tolist() == [0.0] * 4 and obs[0, 1, :4].tolist() == [0.0] * 4
    assert obs[0, 0, 4:8].abs().sum() > 0  # the rest is still there
    args["target"] = [[R_C - 0.05, 0.0]]
    obs = _obs(**args)
    assert float(obs[0, 0, 0]) == pytest.approx((R_C - 0.05) * math.cos(0.3), rel=1e-5)
    assert obs[0, 1, :4].tolist() == [0.0] * 4  # AUV 1 is still too far (40 m)
    args["target"] = [[R_C + 0.05, 0.0]]
    unmasked = _obs(**args, mask=False)
    assert float(unmasked[0, 0, 0]) == pytest.approx((R_C + 0.05) * math.cos(0.3), rel=1e-5)


def test_others_beyond_comm_range_are_zeroed():
    pos = [[[0.0, 0.0], [R_COMM + 1.0, 0.0], [R_COMM - 1.0, 0.0]]]
    vel = [[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]
    obs = _obs(pos, [[0.0, 0.0, 0.0]], vel, [[0.0, 3.0]], [[0.0, 0.0]], [], n_o=0)
    assert obs[0, 0, 4:8].tolist() == [0.0] * 4  # AUV 1 out of range of AUV 0
    assert obs[0, 0, 8:12].tolist() == pytest.approx([R_COMM - 1.0, 0.0, 0.0, 1.0], rel=1e-6)
    assert obs[0, 1, 4:8].tolist() == [0.0] * 4  # symmetric
    assert obs[0, 1, 8:12].tolist() == pytest.approx([-2.0, 0.0, -1.0, 1.0], abs=1e-3)  # 2 m apart


# --------------------------------------------------------------------------- obstacles
# edges 14, 9, 19, 199
OBST = [(0.0, 15.0, 1.0), (-10.0, 0.0, 1.0), (20.0, 0.0, 1.0), (200.0, 0.0, 1.0)]


def _obstacle_part(n_o, obstacles=OBST, heading=0.0):
    obs = _obs(
        [[[0.0, 0.0], [0.0, -300.0]]],
        [[heading, 0.0]],
        [[[0.0, 0.0], [0.0, 0.0]]],
        [[5.0, 0.0]],
        [[0.0, 0.0]],
        obstacles,
        n_o=n_o,
    )
    assert obs.shape[-1] == observation_size(2, n_o)
    return obs[0, 0, 8:].tolist(), obs[0, 1, 8:].tolist()


def test_obstacle_features_nearest_first():
    feats, _ = _obstacle_part(2)
    assert feats == pytest.approx([-_em(9.0), 0.0, 0.0, _em(14.0)], abs=1e-4)
    assert _em(9.0) > _em(14.0) > _em(19.0) > 0


def test_obstacle_features_zero_when_undetected_and_padded():
    feats, far = _obstacle_part(4)
    assert feats == pytest.approx([-_em(9.0), 0, 0, _em(14.0), _em(19.0), 0, 0, 0], abs=1e-4)
    assert far == [0.0] * 8  # AUV 1 (300 m away) detects none
    feats6, _ = _obstacle_part(6)  # more slots than obstacles: zero padding
    assert feats6 == pytest.approx(feats + [0.0] * 4, abs=1e-4)
    none, _ = _obstacle_part(2, obstacles=[])
    assert none == [0.0] * 4
    only_far, _ = _obstacle_part(2, obstacles=[OBST[3]])
    assert only_far == [0.0] * 4


def test_obstacle_features_rotate_with_heading_and_clamp_inside():
    feats, _ = _obstacle_part(1, heading=math.pi / 2)  # nearest (-10, 0) is to the AUV's left
    assert feats == pytest.approx([0.0, _em(9.0)], abs=1e-4)
    inside, _ = _obstacle_part(1, obstacles=[(0.5, 0.0, 2.0)])  # edge < 1 m: EM of 1 m
    assert inside == pytest.approx([_em(1.0), 0.0], abs=1e-4)


def test_noise_is_added_to_relative_states():
    args = dict(
        pos=[[[0.0, 0.0], [0.0, 30.0]]],
        heading=[[0.0, 0.0]],
        auv_vel=[[[0.0, 0.0], [0.0, 0.0]]],
        target=[[10.0, 0.0]],
        target_vel=[[0.0, 0.0]],
        obstacles=[(0.0, -12.0, 2.0)],
    )
    clean = _obs(**args)
    noisy = _obs(**args, noise=torch.ones(1, 2, 4, 2))
    diff = (noisy - clean)[0]
    assert diff[0, :8].tolist() == pytest.approx([1.0] * 8)
    assert diff[:, 8:].abs().max() == 0  # obstacle features are not perturbed
    assert diff[1, :4].tolist() == [0.0] * 4  # AUV 1 does not see the target: masked after noise


# --------------------------------------------------------------------------- invariance
def _rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return torch.tensor([[c, -s], [s, c]], dtype=torch.float64)


@pytest.mark.parametrize(
    "phi, shift", [(0.7, (13.0, -7.0)), (-2.5, (-40.0, 100.0)), (math.pi, (0.0, 0.0))]
)
def test_invariance_to_translating_and_rotating_the_world(phi, shift):
    gen = torch.Generator().manual_seed(3)
    b, n = 5, 3
    pos = 15 * torch.randn(b, n, 2, generator=gen, dtype=torch.float64)
    target = 10 * torch.randn(b, 2, generator=gen, dtype=torch.float64)
    heading = 3 * torch.randn(b, n, generator=gen, dtype=torch.float64)
    vel = torch.randn(b, n, 2, generator=gen, dtype=torch.float64)
    tvel = torch.randn(b, 2, generator=gen, dtype=torch.float64)
    obst = torch.tensor(
        [[0.0, 0.0, 3.0], [10.0, 10.0, 4.0], [-15.0, 5.0, 2.0]], dtype=torch.float64
    )
    R, t = _rot(phi), torch.tensor(shift, dtype=torch.float64)

    def f(pos, target, heading, vel, tvel, obst):
        geo = world_geometry(pos, target, obst)
        return build_observation(
            geo,
            heading,
            vel,
            tvel,
            others_index(n),
            sonar=SONAR,
            detection_radius=R_C,
            comm_range=R_COMM,
            n_obstacles_observed=2,
        )

    o1 = f(pos, target, heading, vel, tvel, obst)
    obst2 = torch.cat((obst[:, :2] @ R.T + t, obst[:, 2:]), dim=-1)
    o2 = f(pos @ R.T + t, target @ R.T + t, heading + phi, vel @ R.T, tvel @ R.T, obst2)
    assert o1.abs().sum() > 0 and (o1[..., :4] != 0).any() and (o1[..., -4:] != 0).any()
    assert torch.allclose(o1, o2, atol=1e-8)


def _transformed_scenario(sid, phi_deg, shift):
    raw = OmegaConf.to_container(load_scenario_config(sid), resolve=True)
    R = _rot(math.radians(phi_deg))
    t = torch.tensor(shift, dtype=torch.float64)

    def tr(p):
        return (torch.tensor(p, dtype=torch.float64) @ R.T + t).tolist()

    raw["target"]["start"] = tr(raw["target"]["start"])
    raw["target"]["heading_deg"] += phi_deg
    raw["start"]["heading_deg"] += phi_deg
    for ob in raw["obstacles"]:
        ob["center"] = tr(ob["center"])
    raw["name"] = f"{sid}_rotated"
    return raw


def test_env_observations_invariant_under_world_transform():
    """The same actions in scenario 4 and in a rotated, shifted copy give the same observations
    (and rewards), and world positions that map onto each other."""
    phi, shift = 37.0, (13.0, -7.0)
    a = make_env(4, num_envs=2, n_agents=3, substeps=1)
    b = make_env(_transformed_scenario("4", phi, shift), num_envs=2, n_agents=3, substeps=1)
    ta, tb = a.reset(), b.reset()
    R = _rot(math.radians(phi)).float()
    gen = torch.Generator().manual_seed(0)
    for k in range(25):
        assert torch.allclose(
            ta["agents", "observation"], tb["agents", "observation"], atol=2e-3
        ), k
        pa = ta["agents", "position"] @ R.T + torch.tensor(shift)
        assert torch.allclose(pa, tb["agents", "position"], atol=2e-3)
        act = torch.rand(2, 3, 2, generator=gen) * torch.tensor([2.4, 2.0]) - torch.tensor(
            [0.0, 1.0]
        )
        ta["agents", "action"] = act
        tb["agents", "action"] = act.clone()
        ta, tb = a.step(ta)["next"], b.step(tb)["next"]
        assert torch.allclose(ta["agents", "reward"], tb["agents", "reward"], atol=2e-3)
        assert torch.equal(ta["done"], tb["done"])
