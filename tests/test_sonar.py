"""Sonar equations (paper eq. 5-9) at Table 1 values."""

from __future__ import annotations

import math

import pytest
import torch

from fisher_rl.sim.sonar import (
    SonarParams,
    active_echo_margin,
    communication_range,
    detection_radius,
    passive_echo_margin,
    thorp_absorption,
    transmission_loss,
)

ALPHA_10 = 0.11 * 100 / 101 + 44 * 100 / 4200 + 2.75e-4 * 100 + 0.003  # dB/km at 10 kHz


def test_thorp_absorption_at_10_khz():
    assert ALPHA_10 == pytest.approx(1.18703, abs=1e-5)
    assert thorp_absorption(10.0) == pytest.approx(ALPHA_10, rel=1e-12)
    # another hand value: f = 1 kHz
    a1 = 0.11 * 1 / 2 + 44 * 1 / 4101 + 2.75e-4 + 0.003
    assert thorp_absorption(1.0) == pytest.approx(a1, rel=1e-12)
    # tensors work and absorption grows with frequency
    f = torch.tensor([1.0, 5.0, 10.0, 20.0, 50.0], dtype=torch.float64)
    a = thorp_absorption(f)
    assert float(a[2]) == pytest.approx(ALPHA_10)
    assert bool((a.diff() > 0).all())


def test_transmission_loss_by_hand():
    tl100 = 20 * math.log10(100) + 100 * ALPHA_10 * 1e-3  # = 40.1187
    assert tl100 == pytest.approx(40.11870, abs=1e-5)
    assert transmission_loss(100.0) == pytest.approx(tl100, rel=1e-12)
    assert transmission_loss(1000.0) == pytest.approx(60 + ALPHA_10, rel=1e-12)
    # other frequency
    assert transmission_loss(100.0, f_khz=1.0) == pytest.approx(40 + 0.1 * thorp_absorption(1.0))
    # distances below 1 m are clamped (TL never negative)
    assert transmission_loss(0.2) == pytest.approx(transmission_loss(1.0))
    assert transmission_loss(torch.tensor(0.0)).item() == pytest.approx(ALPHA_10 * 1e-3, rel=1e-5)


def test_active_echo_margin_is_56_minus_2tl_at_table1():
    # SL - 2 TL + TS - (NL - DI) - DT = 100 + 3 - 27 - 20 - 2 TL
    p = SonarParams()
    assert (
        p.source_level,
        p.target_strength,
        p.directivity_index,
        p.detection_threshold,
        p.noise_level,
        p.frequency_khz,
    ) == (100, 3, 3, 20, 30, 10)
    for d in (1.0, 12.0, 25.0, 100.0):
        assert active_echo_margin(d) == pytest.approx(56 - 2 * transmission_loss(d), abs=1e-12)
    assert active_echo_margin(100.0) == pytest.approx(56 - 2 * 40.1187030, abs=1e-6)


def test_passive_echo_margin_is_53_minus_tl_at_table1():
    # SL - TL - NL + DI - DT = 100 - 30 + 3 - 20 - TL
    for d in (1.0, 100.0, 421.0):
        assert passive_echo_margin(d) == pytest.approx(53 - transmission_loss(d), abs=1e-12)


def test_detection_radius_is_the_echo_margin_root():
    r = detection_radius()
    assert r == pytest.approx(25.03, abs=0.01)
    assert active_echo_margin(r) == pytest.approx(0.0, abs=1e-6)
    assert active_echo_margin(r - 0.01) > 0
    assert active_echo_margin(r + 0.01) < 0
    # TL(r_c) = 28 dB
    assert transmission_loss(r) == pytest.approx(28.0, abs=1e-6)


def test_communication_range_is_the_passive_margin_root():
    r = communication_range()
    assert r == pytest.approx(421.7, abs=0.05)
    assert passive_echo_margin(r) == pytest.approx(0.0, abs=1e-6)
    assert passive_echo_margin(r - 0.1) > 0
    assert passive_echo_margin(r + 0.1) < 0


@pytest.mark.parametrize(
    "override, direction",
    [
        ({"source_level": 110.0}, +1),
        ({"source_level": 90.0}, -1),
        ({"noise_level": 40.0}, -1),
        ({"directivity_index": 9.0}, +1),
        ({"detection_threshold": 10.0}, +1),
        ({"frequency_khz": 50.0}, -1),
        ({"frequency_khz": 1.0}, +1),
    ],
)
def test_overrides_move_both_radii_the_right_way(override, direction):
    for fn in (detection_radius, communication_range):
        base, new = fn(), fn(**override)
        assert (new - base) * direction > 0, (fn.__name__, override, base, new)


def test_target_strength_only_affects_the_active_radius():
    assert detection_radius(target_strength=9.0) > detection_radius()
    assert communication_range(target_strength=9.0) == communication_range()
    # +6 dB two-way = +3 dB on TL: r grows by about 10^(3/20) (absorption is tiny here)
    assert detection_radius(target_strength=9.0) / detection_radius() == pytest.approx(
        10**0.15, rel=0.01
    )


def test_radius_edge_cases_and_validation():
    assert detection_radius(source_level=10.0) == 0.0  # no echo even at 1 m
    with pytest.raises(ValueError, match="frequency_khz must be > 0"):
        SonarParams(frequency_khz=0.0)
    with pytest.raises(TypeError):
        detection_radius(not_a_field=1.0)


def test_batched_tensor_input():
    d = torch.tensor([[5.0, 25.0, 100.0], [300.0, 421.0, 1000.0]])
    tl = transmission_loss(d)
    assert tl.shape == d.shape and tl.dtype == torch.float32
    ref = torch.tensor([[transmission_loss(float(x)) for x in row] for row in d])
    assert torch.allclose(tl, ref, rtol=1e-5)
    em_a, em_p = active_echo_margin(d), passive_echo_margin(d)
    assert em_a.shape == em_p.shape == d.shape
    assert torch.allclose(em_a, 56 - 2 * ref, atol=1e-4)
    assert torch.allclose(em_p, 53 - ref, atol=1e-4)
    # monotone decreasing in distance
    flat = active_echo_margin(torch.linspace(1, 500, 200))
    assert bool((flat.diff() < 0).all())
