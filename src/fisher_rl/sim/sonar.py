"""Sonar equations (paper eq. 5-9): transmission loss, echo margins and their ranges.

All levels are in dB, distances in metres, the centre frequency in kHz (Thorp's formula
takes kHz and returns dB/km).  ``EM`` falls monotonically with distance, so each detection
radius is the root of ``EM(d) = 0``, found by bisection once per parameter set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import torch

__all__ = [
    "SonarParams",
    "thorp_absorption",
    "transmission_loss",
    "active_echo_margin",
    "passive_echo_margin",
    "detection_radius",
    "communication_range",
]


@dataclass(frozen=True)
class SonarParams:
    """Table 1 of the paper."""

    source_level: float = 100.0  # SL
    target_strength: float = 3.0  # TS
    directivity_index: float = 3.0  # DI
    detection_threshold: float = 20.0  # DT
    noise_level: float = 30.0  # NL
    frequency_khz: float = 10.0  # f

    def __post_init__(self) -> None:
        if not self.frequency_khz > 0:
            raise ValueError(f"sonar frequency_khz must be > 0, got {self.frequency_khz}")


def thorp_absorption(f_khz: float | torch.Tensor) -> float | torch.Tensor:
    """alpha(f) in dB/km, eq. 8."""
    f2 = f_khz * f_khz
    return 0.11 * f2 / (1 + f2) + 44 * f2 / (4100 + f2) + 2.75e-4 * f2 + 0.003


def transmission_loss(d: torch.Tensor | float, f_khz: float = 10.0) -> torch.Tensor | float:
    """TL = 20 lg(d) + d alpha(f) 1e-3, eq. 7 (d in metres, clamped to >= 1 m)."""
    alpha = thorp_absorption(f_khz)
    if isinstance(d, torch.Tensor):
        d = d.clamp_min(1.0)
        return 20.0 * torch.log10(d) + d * (alpha * 1e-3)
    d = max(float(d), 1.0)
    return 20.0 * math.log10(d) + d * alpha * 1e-3


def active_echo_margin(d, p: SonarParams = SonarParams()):
    """EM = SL - 2 TL + TS - (NL - DI) - DT, eq. 5 (AUV -> target/obstacle -> AUV)."""
    return (
        p.source_level
        - 2.0 * transmission_loss(d, p.frequency_khz)
        + p.target_strength
        - (p.noise_level - p.directivity_index)
        - p.detection_threshold
    )


def passive_echo_margin(d, p: SonarParams = SonarParams()):
    """EM = SL - TL - NL + DI - DT, eq. 6 (AUV <-> AUV communication)."""
    return (
        p.source_level
        - transmission_loss(d, p.frequency_khz)
        - p.noise_level
        + p.directivity_index
        - p.detection_threshold
    )


def _root(fn, lo: float = 1.0, hi: float = 1.0e6) -> float:
    """Largest d with fn(d) >= 0 for a decreasing fn (bisection to 1e-9 m)."""
    if fn(lo) < 0:
        return 0.0
    if fn(hi) >= 0:
        return hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if fn(mid) >= 0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-9:
            break
    return lo


@lru_cache(maxsize=64)
def _radius(kind: str, p: SonarParams) -> float:
    fn = active_echo_margin if kind == "active" else passive_echo_margin
    return _root(lambda d: fn(d, p))


def detection_radius(**overrides) -> float:
    """Active-sonar detection radius r_c (m), eq. 9; Table 1 gives about 25.03 m.

    Keyword overrides are :class:`SonarParams` fields, e.g. ``detection_radius(source_level=110)``.
    """
    return _radius("active", SonarParams(**overrides))


def communication_range(**overrides) -> float:
    """Passive-sonar range (m) at which AUV-to-AUV messages still clear DT; about 421.7 m."""
    return _radius("passive", SonarParams(**overrides))
