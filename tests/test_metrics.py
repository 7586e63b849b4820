"""The paper's six indicators and the journal's algebraic connectivity on hand-made trajectories."""

from __future__ import annotations

import math
import statistics as st

import pytest
import torch

from fisher_rl.envs.metrics import INDICATORS, algebraic_connectivity, tracking_indicators
from fisher_rl.sim.sonar import SonarParams, communication_range, transmission_loss

DT = 0.08

# target fixed at the origin; two AUVs over four steps; one obstacle at (20, 0) of radius 5
A = [(12.0, 0.0), (0.0, 16.0), (0.0, -9.0), (6.0, 8.0)]
B = [(-12.0, 16.0), (-12.0, 16.0), (14.0, 0.0), (-6.0, -8.0)]
OBST = torch.tensor([[20.0, 0.0, 5.0]])
MIN_DIST = [12.0, 16.0, 9.0, 10.0]  # target to the nearest AUV: min(|A|, |B|)
CONSIST = [math.hypot(24, 16), 12.0, math.hypot(14, 9), 20.0]  # |A - B|
# closest AUV-to-obstacle-edge distance per step: 8-5, |(20,16)|-5, 6-5, |(14,8)|-5
CLOSEST = [3.0, math.hypot(20, 16) - 5, 1.0, math.hypot(14, 8) - 5]


def _traj():
    auv = torch.tensor([[a, b] for a, b in zip(A, B, strict=True)])  # [T, N, 2]
    tgt = torch.zeros(len(A), 2)
    return auv, tgt


def _a(d, p=SonarParams()):
    """Passive SNR a_ij = SL - TL(d) - NL + DI (= 73 - TL at Table 1)."""
    return (
        p.source_level - transmission_loss(d, p.frequency_khz) - p.noise_level + p.directivity_index
    )


def test_hand_trajectory_checks():
    """The hand values above, from their definitions."""
    for a, b, m, c in zip(A, B, MIN_DIST, CONSIST, strict=True):
        assert min(math.hypot(*a), math.hypot(*b)) == m
        assert math.dist(a, b) == pytest.approx(c)


def test_indicators_on_constructed_trajectory():
    auv, tgt = _traj()
    out = tracking_indicators(auv, tgt, OBST, DT)
    assert set(INDICATORS) <= set(out)
    assert float(out["min_distance_mean"]) == pytest.approx(st.fmean(MIN_DIST))  # 11.75
    assert float(out["min_distance_mean"]) == pytest.approx(11.75)
    # sqrt(7.1875)
    assert float(out["min_distance_std"]) == pytest.approx(st.pstdev(MIN_DIST), rel=1e-5)
    assert float(out["min_distance_std"]) == pytest.approx(math.sqrt(7.1875), rel=1e-5)
    assert float(out["consistency_mean"]) == pytest.approx(st.fmean(CONSIST), rel=1e-6)
    assert float(out["consistency_std"]) == pytest.approx(st.pstdev(CONSIST), rel=1e-5)
    assert float(out["min_obstacle_distance"]) == pytest.approx(min(CLOSEST)) == 1.0
    # within 8 m of the obstacle edge at steps 0 (3 m) and 2 (1 m)
    assert float(out["danger_time"]) == pytest.approx(2 * DT)
    assert float(out["episode_length"]) == pytest.approx(4 * DT)
    lam = [2 * _a(c) for c in CONSIST]  # N = 2, always linked (all < 421 m)
    assert float(out["algebraic_connectivity"]) == pytest.approx(st.fmean(lam), rel=1e-5)


def test_danger_time_threshold():
    auv, tgt = _traj()
    # d_safe = 12 also counts step 3 (11.12 m); d_safe = 1 counts nothing (strictly closer)
    assert float(
        tracking_indicators(auv, tgt, OBST, DT, d_safe=12.0)["danger_time"]
    ) == pytest.approx(3 * DT)
    assert float(tracking_indicators(auv, tgt, OBST, DT, d_safe=1.0)["danger_time"]) == 0.0
    assert float(tracking_indicators(auv, tgt, OBST, 0.5)["danger_time"]) == pytest.approx(1.0)


def test_valid_mask():
    auv, tgt = _traj()
    valid = torch.tensor([True, True, False, False])
    out = tracking_indicators(auv, tgt, OBST, DT, valid=valid)
    assert float(out["min_distance_mean"]) == pytest.approx(14.0)
    assert float(out["min_distance_std"]) == pytest.approx(2.0)
    assert float(out["consistency_mean"]) == pytest.approx((CONSIST[0] + 12.0) / 2)
    assert float(out["consistency_std"]) == pytest.approx((CONSIST[0] - 12.0) / 2, rel=1e-5)
    assert float(out["min_obstacle_distance"]) == pytest.approx(3.0)  # step 2 (1 m) is masked out
    assert float(out["danger_time"]) == pytest.approx(DT)
    assert float(out["episode_length"]) == pytest.approx(2 * DT)


def test_batched_episodes_match_single_calls():
    auv, tgt = _traj()
    auv_b = torch.stack((auv, auv.flip(0)))  # [2, T, N, 2]
    tgt_b = torch.stack((tgt, tgt))
    valid = torch.tensor([[True] * 4, [True, True, False, False]])
    out = tracking_indicators(auv_b, tgt_b, OBST, DT, valid=valid)
    for k, v in out.items():
        assert v.shape == (2,), k
    for i in range(2):
        single = tracking_indicators(auv_b[i], tgt_b[i], OBST, DT, valid=valid[i])
        for k in out:
            assert float(out[k][i]) == pytest.approx(float(single[k]), rel=1e-5), k
    # the reversed episode, cut to its first two steps = original steps 3 and 2
    assert float(out["min_distance_mean"][1]) == pytest.approx((10.0 + 9.0) / 2)
    assert float(out["min_obstacle_distance"][1]) == pytest.approx(1.0)


def test_no_obstacles():
    auv, tgt = _traj()
    out = tracking_indicators(auv, tgt, torch.zeros(0, 3), DT)
    assert (
        math.isinf(float(out["min_obstacle_distance"])) and float(out["min_obstacle_distance"]) > 0
    )
    assert float(out["danger_time"]) == 0.0
    assert float(out["min_distance_mean"]) == pytest.approx(11.75)
    batched = tracking_indicators(
        torch.stack((auv, auv)), torch.stack((tgt, tgt)), torch.zeros(0, 3), DT
    )
    assert batched["min_obstacle_distance"].shape == (2,) and batched["danger_time"].tolist() == [
        0.0,
        0.0,
    ]


def test_moving_target_and_three_auvs():
    # one step, target at (1, 1): AUVs at (13, 1), (-11, 1), (1, 6) -> distances 12, 12, 5
    auv = torch.tensor([[[13.0, 1.0], [-11.0, 1.0], [1.0, 6.0]]])
    tgt = torch.tensor([[1.0, 1.0]])
    out = tracking_indicators(auv, tgt, torch.zeros(0, 3), DT)
    assert float(out["min_distance_mean"]) == pytest.approx(5.0)
    assert float(out["min_distance_std"]) == 0.0
    # consistency for N > 2: mean pairwise distance (24 + 13 + 13) / 3
    assert float(out["consistency_mean"]) == pytest.approx(50.0 / 3)


# --------------------------------------------------------------------------- connectivity
@pytest.mark.parametrize("d", [1.0, 16.0, 100.0, 421.0])
def test_connectivity_two_auvs_linked(d):
    lam = algebraic_connectivity(torch.tensor([[0.0, 0.0], [d, 0.0]]))
    assert _a(d) >= 20.0
    assert float(lam) == pytest.approx(2 * _a(d), rel=1e-5)
    if d == 100.0:
        assert float(lam) == pytest.approx(2 * (100 - 40.118703 - 30 + 3), rel=1e-6)  # 65.7626


def test_connectivity_two_auvs_beyond_range():
    r = communication_range()  # the largest d with a_ij >= DT
    assert float(algebraic_connectivity(torch.tensor([[0.0, 0.0], [r + 1.0, 0.0]]))) == 0.0
    assert float(algebraic_connectivity(torch.tensor([[0.0, 0.0], [r - 1.0, 0.0]]))) > 2 * 20.0
    assert float(algebraic_connectivity(torch.tensor([[0.0, 0.0], [0.0, 1000.0]]))) == 0.0


def test_connectivity_three_auvs_by_hand():
    # a path graph: 0 -300 m- 1 -300 m- 2 (0 and 2 are 600 m apart, beyond range)
    # L = w [[1, -1, 0], [-1, 2, -1], [0, -1, 1]] has eigenvalues 0, w, 3w -> lambda_2 = w
    w = _a(300.0)
    assert w >= 20.0 > _a(600.0)
    lam = algebraic_connectivity(torch.tensor([[0.0, 0.0], [300.0, 0.0], [600.0, 0.0]]))
    assert float(lam) == pytest.approx(w, rel=1e-5)
    # equilateral triangle, side 100: L = a (3 I - 1 1^T), eigenvalues 0, 3a, 3a
    h = 100 * math.sqrt(3) / 2
    tri = torch.tensor([[0.0, 0.0], [100.0, 0.0], [50.0, h]])
    assert float(algebraic_connectivity(tri)) == pytest.approx(3 * _a(100.0), rel=1e-5)
    # one AUV out of reach: the graph is disconnected
    far = torch.tensor([[0.0, 0.0], [100.0, 0.0], [5000.0, 0.0]])
    assert float(algebraic_connectivity(far)) == pytest.approx(0.0, abs=1e-4)


def test_connectivity_batched_and_sonar_override():
    pos = torch.tensor([[[0.0, 0.0], [100.0, 0.0]], [[0.0, 0.0], [300.0, 0.0]]]).expand(3, 2, 2, 2)
    lam = algebraic_connectivity(pos)
    assert lam.shape == (3, 2)
    assert lam[:, 0].tolist() == pytest.approx([2 * _a(100.0)] * 3, rel=1e-5)
    assert lam[:, 1].tolist() == pytest.approx([2 * _a(300.0)] * 3, rel=1e-5)
    loud = SonarParams(source_level=110.0)
    assert float(algebraic_connectivity(pos[0, 0], loud)) == pytest.approx(
        2 * _a(100.0, loud), rel=1e-5
    )
