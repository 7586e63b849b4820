"""Aggregate statistics of evaluation runs, after Agarwal et al. (2021), with ``scipy.stats.bootstrap``.

A method's scores form one array per training seed (that seed's evaluation episodes). The
bootstrap is **stratified by training seed**: every resample redraws each seed's episodes from
that seed's own, so each seed keeps its weight and a method evaluated with one seed (the experts)
still gets an interval over its episodes. Intervals are percentile intervals of 2,000 resamples
from a fixed random state, so a report is the same every time it is rebuilt.

* :func:`iqm`: the interquartile mean (``scipy.stats.trim_mean(x, 0.25)``) over all
  (seed x episode) runs, robust to a few outlying episodes and more efficient than the median.
* :func:`iqm_interval`: the IQM with its 95 % stratified-bootstrap interval.
* :func:`probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a run X of method A and a run Y
  of method B (the Mann-Whitney statistic over all pairs), with its interval; ``higher=False``
  for indicators where less is better (danger time, standard deviations).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

__all__ = ["iqm", "iqm_interval", "probability_of_improvement", "RESAMPLES", "CONFIDENCE"]

RESAMPLES = 2000
CONFIDENCE = 0.95
_SEED = 0


def _strata(runs: Sequence[Sequence[float]]) -> list[np.ndarray]:
    out = [np.asarray(r, dtype=float).ravel() for r in runs]
    out = [r[np.isfinite(r)] for r in out]
    return [r for r in out if r.size]


def iqm(runs: Sequence[Sequence[float]]) -> float:
    """The interquartile mean of every run of every stratum (NaN when there is none)."""
    x = np.concatenate(_strata(runs)) if _strata(runs) else np.array([])
    return float(stats.trim_mean(x, 0.25)) if x.size else float("nan")


def _bootstrap(data: list[np.ndarray], statistic) -> tuple[float, float]:
    values = np.concatenate(data)
    if np.all(values == values[0]):
        v = float(statistic(*[d[None, :] for d in data], axis=-1)[0])
        return v, v  # every run equal: nothing to resample
    # a stratum of one run resamples to itself; scipy wants two or more per sample
    data = [np.repeat(d, 2) if d.size == 1 else d for d in data]
    res = stats.bootstrap(tuple(data), statistic, n_resamples=RESAMPLES, vectorized=True, paired=False,
                          confidence_level=CONFIDENCE, method="percentile", batch=250,
                          random_state=np.random.default_rng(_SEED))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm_interval(runs: Sequence[Sequence[float]]) -> tuple[float, float, float] | None:
    """``(IQM, low, high)`` over the runs (one sequence per seed), or None without finite runs."""
    data = _strata(runs)
    if not data:
        return None

    def statistic(*samples, axis=-1):
        return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)

    low, high = _bootstrap(data, statistic)
    return iqm(data), low, high


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over the last axes of ``x`` [..., m] and ``y`` [..., n]."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-1, -2))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-1, -2))
    return gt + 0.5 * eq


def probability_of_improvement(a_runs: Sequence[Sequence[float]], b_runs: Sequence[Sequence[float]],
                               higher: bool = True) -> tuple[float, float, float] | None:
    """``(P(A better than B), low, high)``; each method's seeds are its strata."""
    a, b = _strata(a_runs), _strata(b_runs)
    if not a or not b:
        return None
    sign = 1.0 if higher else -1.0
    a, b = [sign * x for x in a], [sign * x for x in b]
    na = len(a)

    def statistic(*samples, axis=-1):
        return _poi(np.concatenate(samples[:na], axis=axis), np.concatenate(samples[na:], axis=axis))

    point = float(_poi(np.concatenate(a), np.concatenate(b)))
    low, high = _bootstrap([*a, *b], statistic)
    return point, low, high
