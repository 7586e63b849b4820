"""The tracking reward of eq. 12-15 on hand-made distances (Table 1 constants)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from fisher_rl.config import RewardConfig
from fisher_rl.envs.rewards import REWARD_SETTINGS, reward_terms, reward_weights, tracking_reward

INF = math.inf


def _case():
    """One env, three AUVs, two obstacles.

    d_target = (10, 15, 20); AUV distances d01 = 5, d02 = 20, d12 = 17;
    obstacle edge distances AUV0 (2, 30), AUV1 (-1 inside, 7), AUV2 (50, 8 exactly d_safe).
    """
    d_target = torch.tensor([[10.0, 15.0, 20.0]])
    d_auv = torch.tensor([[[INF, 5.0, 20.0], [5.0, INF, 17.0], [20.0, 17.0, INF]]])
    d_obst = torch.tensor([[[2.0, 30.0], [-1.0, 7.0], [50.0, 8.0]]])
    return d_target, d_auv, d_obst


# hand values of the terms (d_min^t = 12, d_safe = 8, d_min^l = 16)
R_TI = [0.0, 3.0, 8.0]  # max(d_i - 12, 0)
R_O = [(8 - 5) + (8 - 2), (8 - 5) + (8 + 1) + (8 - 7), 0.0]  # = 9, 13, 0
R_L = [0.0, 0.0, 17.0 - 16.0]  # max(min_j d_ij - 16, 0)
# w3 r_o + w4 r_l + r_b = 1.2, 0.4, 2.9
BASE = [-0.2 * o - 0.1 * l + 3.0 for o, l in zip(R_O, R_L, strict=True)]


def test_table1_defaults_and_settings():
    c = RewardConfig()
    assert (c.a, c.w3, c.w4, c.r_b) == (-0.125, -0.2, -0.1, 3.0)
    assert (c.d_min_target, c.d_safe, c.d_min_swarm) == (12.0, 8.0, 16.0)
    assert c.setting == "mixed" and c.team_aggregate == "min"
    assert REWARD_SETTINGS == {"cooperative": (1.0, 0.0), "mixed": (0.5, 0.5), "split": (0.0, 1.0)}
    for name, w in REWARD_SETTINGS.items():
        assert reward_weights(name) == w


def test_reward_terms_by_hand():
    t = reward_terms(*_case(), RewardConfig())
    assert t["r_ti"][0].tolist() == pytest.approx(R_TI)
    assert t["r_o"][0].tolist() == pytest.approx(R_O)
    assert R_O == [9.0, 13.0, 0.0]
    assert t["r_l"][0].tolist() == pytest.approx(R_L)
    assert t["r_tc"][0].tolist() == pytest.approx([0.0, 0.0, 0.0])  # min_i r_ti
    for v in t.values():
        assert v.shape == (1, 3)


def test_team_aggregate_min_vs_max():
    d = _case()
    t_min = reward_terms(*d, RewardConfig(team_aggregate="min"))
    t_max = reward_terms(*d, RewardConfig(team_aggregate="max"))
    assert t_min["r_tc"][0].tolist() == [0.0] * 3
    assert t_max["r_tc"][0].tolist() == [8.0] * 3
    # the per-AUV terms do not depend on the aggregate
    for k in ("r_ti", "r_o", "r_l"):
        assert torch.equal(t_min[k], t_max[k])


@pytest.mark.parametrize(
    "setting, aggregate, expected",
    [
        # r = a (w1 r_tc + w2 r_ti) + BASE, a = -0.125
        ("cooperative", "min", [b for b in BASE]),  # r_tc = 0
        ("split", "min", [-0.125 * r + b for r, b in zip(R_TI, BASE, strict=True)]),
        ("mixed", "min", [-0.125 * 0.5 * r + b for r, b in zip(R_TI, BASE, strict=True)]),
        ("cooperative", "max", [-0.125 * 8.0 + b for b in BASE]),
        ("split", "max", [-0.125 * r + b for r, b in zip(R_TI, BASE, strict=True)]),
        (
            "mixed",
            "max",
            [-0.125 * (0.5 * 8.0 + 0.5 * r) + b for r, b in zip(R_TI, BASE, strict=True)],
        ),
    ],
)
def test_eq15_three_settings(setting, aggregate, expected):
    r = tracking_reward(*_case(), RewardConfig(setting=setting, team_aggregate=aggregate))
    assert r.shape == (1, 3)
    assert r[0].tolist() == pytest.approx(expected, abs=1e-6)


def test_eq15_literal_numbers():
    """The same, written out: BASE = (1.2, 0.4, 2.9)."""
    assert BASE == pytest.approx([1.2, 0.4, 2.9])
    r = tracking_reward(*_case(), RewardConfig(setting="split"))
    assert r[0].tolist() == pytest.approx([1.2, 0.4 - 0.375, 2.9 - 1.0], abs=1e-6)
    r = tracking_reward(*_case(), RewardConfig(setting="mixed"))
    assert r[0].tolist() == pytest.approx([1.2, 0.4 - 0.1875, 2.9 - 0.5], abs=1e-6)


def test_ideal_formation_earns_the_bonus():
    """Every AUV at d_min^t, 16 m apart, far from obstacles: every term is zero, r = r_b."""
    d_t = torch.tensor([[12.0, 11.0]])
    d_auv = torch.tensor([[[INF, 16.0], [16.0, INF]]])
    d_o = torch.tensor([[[8.0], [40.0]]])
    for s in REWARD_SETTINGS:
        r = tracking_reward(d_t, d_auv, d_o, RewardConfig(setting=s))
        assert r.tolist() == [[3.0, 3.0]]


def test_no_obstacles_and_batches():
    d_t, d_auv, d_o = _case()
    empty = torch.zeros(1, 3, 0)
    t = reward_terms(d_t, d_auv, empty, RewardConfig())
    assert t["r_o"][0].tolist() == pytest.approx([3.0, 3.0, 0.0])  # only the AUV part
    # batch of two different envs == each env alone
    d_t2 = torch.cat((d_t, d_t + 5.0))
    d_auv2 = torch.cat((d_auv, d_auv * 2))
    d_o2 = torch.cat((d_o, d_o + 1.0))
    cfg = RewardConfig(setting="cooperative", team_aggregate="max")
    r2 = tracking_reward(d_t2, d_auv2, d_o2, cfg)
    for b in range(2):
        assert torch.allclose(
            r2[b], tracking_reward(d_t2[b : b + 1], d_auv2[b : b + 1], d_o2[b : b + 1], cfg)[0]
        )
    # r_tc aggregates within an env, never across envs: env 1 has r_ti = (3, 8, 13) -> max 13
    t2 = reward_terms(d_t2, d_auv2, d_o2, cfg)
    assert t2["r_tc"][:, 0].tolist() == [8.0, 13.0]


def test_custom_constants():
    cfg = replace(
        RewardConfig(setting="split"),
        a=-1.0,
        w3=-1.0,
        w4=-1.0,
        r_b=0.0,
        d_min_target=10.0,
        d_safe=6.0,
        d_min_swarm=10.0,
    )
    r = tracking_reward(*_case(), cfg)
    # r_ti = (0, 5, 10); r_o = (1 + 4, 1 + 7, 0); r_l = (0, 0, 7)
    assert r[0].tolist() == pytest.approx([-(0 + 5 + 0), -(5 + 8 + 0), -(10 + 0 + 7)])


def test_unknown_setting_and_aggregate():
    with pytest.raises(
        ValueError,
        match=r"unknown reward setting 'greedy'; expected one of cooperative, mixed, split",
    ):
        reward_weights("greedy")
    with pytest.raises(ValueError, match=r"unknown reward setting 'greedy'"):
        tracking_reward(*_case(), RewardConfig(setting="greedy"))
    with pytest.raises(ValueError, match=r"unknown reward team_aggregate 'mean'"):
        reward_terms(*_case(), RewardConfig(team_aggregate="mean"))
