"""Aggregate statistics of evaluation runs, after Agarwal et al. (2021).

A method's scores form one array per training seed (that seed's evaluation episodes). The
intervals come from a **two-level bootstrap**: every resample first redraws the training seeds
with replacement (the outer level, as ``rliable`` resamples runs), then, inside each drawn seed,
that seed's episodes with replacement (the inner level). An interval therefore holds how much
training seeds differ as well as how much episodes do; a method with one seed (the experts)
gets an interval over its episodes alone. Intervals are percentile intervals of 2,000 resamples
from a fixed random state, so a report is the same every time it is rebuilt.

* :func:`iqm`: the interquartile mean (``scipy.stats.trim_mean(x, 0.25)``) over all
  (seed x episode) runs, robust to a few outlying episodes and more efficient than the median.
* :func:`iqm_interval`: the IQM with its 95 % two-level bootstrap interval.
* :func:`probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a run X of method A and a run Y
  of method B (the Mann-Whitney statistic over all pairs), with its interval (each method's
  seeds and episodes resampled on their own); ``higher=False`` for indicators where less is
  better (danger time, standard deviations).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

__all__ = [
    "iqm",
    "iqm_interval",
    "probability_of_improvement",
    "resample_runs",
    "RESAMPLES",
    "CONFIDENCE",
    "INTERVAL_METHOD",
]

RESAMPLES = 2000
CONFIDENCE = 0.95
#: how the intervals resample, in the report's words
INTERVAL_METHOD = (
    "two-level bootstrap: training seeds resampled with replacement, then each drawn seed's "
    "episodes"
)
_SEED = 0
_CHUNK = 250  # resamples drawn at once (bounds the memory of a [chunk, seeds x episodes] draw)


def _strata(runs: Sequence[Sequence[float]]) -> list[np.ndarray]:
    out = [np.asarray(r, dtype=float).ravel() for r in runs]
    out = [r[np.isfinite(r)] for r in out]
    return [r for r in out if r.size]


def iqm(runs: Sequence[Sequence[float]]) -> float:
    """The interquartile mean of every run of every stratum (NaN when there is none)."""
    x = np.concatenate(_strata(runs)) if _strata(runs) else np.array([])
    return float(stats.trim_mean(x, 0.25)) if x.size else float("nan")


def resample_runs(data: list[np.ndarray], n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` two-level resamples of ``data`` (one array of episodes per seed) as ``[n, S x E]``,
    NaN-padded: each row draws ``S`` seeds with replacement, then each drawn seed's episodes with
    replacement (as many as it has), and lays them side by side."""
    sizes = np.array([d.size for d in data])
    width = int(sizes.max())
    padded = np.full((len(data), width), np.nan)
    for i, d in enumerate(data):
        padded[i, : d.size] = d
    seeds = rng.integers(0, len(data), size=(n, len(data)))  # [n, S]
    drawn = sizes[seeds][..., None]  # [n, S, 1]: the episode count of each drawn seed
    episodes = np.floor(rng.random((n, len(data), width)) * drawn).astype(int)
    values = padded[seeds[..., None], episodes]
    values[np.arange(width) >= drawn] = np.nan
    return values.reshape(n, -1)


def _nan_iqm(x: np.ndarray) -> np.ndarray:
    """``trim_mean(row, 0.25)`` of every row of ``x`` over its finite entries (NaN: padding)."""
    s = np.sort(x, axis=-1)  # NaN last
    m = np.isfinite(s).sum(-1)
    cut = np.floor(0.25 * m).astype(int)  # trim_mean trims int(0.25 m) from each end
    csum = np.concatenate(
        [np.zeros((s.shape[0], 1)), np.cumsum(np.nan_to_num(s), axis=-1)], axis=-1
    )
    rows = np.arange(s.shape[0])
    return (csum[rows, m - cut] - csum[rows, cut]) / (m - 2 * cut)


def _nan_poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 per row over the finite entries of ``x`` [n, a] and ``y`` [n, b]."""
    vx, vy = np.isfinite(x), np.isfinite(y)
    pairs = vx[:, :, None] & vy[:, None, :]
    gt = ((x[:, :, None] > y[:, None, :]) & pairs).sum((-1, -2))
    eq = ((x[:, :, None] == y[:, None, :]) & pairs).sum((-1, -2))
    return (gt + 0.5 * eq) / pairs.sum((-1, -2))


def _interval(draw, statistic) -> tuple[float, float]:
    """The percentile interval of ``statistic`` over ``RESAMPLES`` draws ``draw(n, rng)``."""
    rng = np.random.default_rng(_SEED)
    values = []
    for start in range(0, RESAMPLES, _CHUNK):
        values.append(statistic(*draw(min(_CHUNK, RESAMPLES - start), rng)))
    v = np.concatenate(values)
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(v, [tail, 100 - tail])
    return float(low), float(high)


def iqm_interval(runs: Sequence[Sequence[float]]) -> tuple[float, float, float] | None:
    """``(IQM, low, high)`` over the runs (one sequence per seed), or None without finite runs."""
    data = _strata(runs)
    if not data:
        return None
    point = iqm(data)
    values = np.concatenate(data)
    if np.all(values == values[0]):
        return point, point, point  # every run equal: nothing to resample
    low, high = _interval(lambda n, rng: (resample_runs(data, n, rng),), _nan_iqm)
    return point, low, high


def probability_of_improvement(
    a_runs: Sequence[Sequence[float]], b_runs: Sequence[Sequence[float]], higher: bool = True
) -> tuple[float, float, float] | None:
    """``(P(A better than B), low, high)``; each method's seeds, then episodes, are resampled."""
    a, b = _strata(a_runs), _strata(b_runs)
    if not a or not b:
        return None
    sign = 1.0 if higher else -1.0
    a, b = [sign * x for x in a], [sign * x for x in b]
    point = float(_nan_poi(np.concatenate(a)[None], np.concatenate(b)[None])[0])
    values = np.concatenate([*a, *b])
    if np.all(values == values[0]):
        return point, point, point

    def draw(n, rng):
        return resample_runs(a, n, rng), resample_runs(b, n, rng)

    low, high = _interval(draw, _nan_poi)
    return point, low, high
