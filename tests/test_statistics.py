"""IQM, two-level bootstrap intervals and the probability of improvement, against hand values."""

import numpy as np
import pytest
from scipy import stats

from fisher_rl.eval.statistics import (
    _nan_iqm,
    iqm,
    iqm_interval,
    probability_of_improvement,
    resample_runs,
)


def test_iqm_is_the_mean_of_the_middle_half():
    # 1..8: the middle half is 3, 4, 5, 6
    assert iqm([[1, 2, 3, 4], [5, 6, 7, 8]]) == pytest.approx(4.5)
    # the outlier and the lowest run trimmed
    assert iqm([[1.0, 100.0, 2.0, 3.0]]) == pytest.approx(2.5)
    assert np.isnan(iqm([[float("nan")]]))


def test_intervals_cover_the_point_and_narrow_with_more_runs():
    rng = np.random.default_rng(0)
    few = [rng.normal(1.0, 0.3, 10) for _ in range(3)]
    many = [rng.normal(1.0, 0.3, 200) for _ in range(3)]
    p, lo, hi = iqm_interval(few)
    assert lo <= p <= hi and lo < hi
    p2, lo2, hi2 = iqm_interval(many)
    assert hi2 - lo2 < hi - lo and lo2 < 1.0 < hi2
    assert iqm_interval(few) == (p, lo, hi)  # a fixed random state: the same every time
    # one seed of varied episodes still gets an interval; equal runs give a point
    p1, lo1, hi1 = iqm_interval([few[0]])
    assert lo1 < hi1
    assert iqm_interval([[0.0, 0.0], [0.0]]) == (0.0, 0.0, 0.0)
    assert iqm_interval([[float("inf")]]) is None


def test_probability_of_improvement_by_hand():
    # every run of A beats every run of B
    assert probability_of_improvement([[2, 3]], [[0, 1]])[0] == pytest.approx(1.0)
    # A = {1, 3}, B = {2}: one win, one loss
    assert probability_of_improvement([[1, 3]], [[2]])[0] == pytest.approx(0.5)
    # ties count half; lower is better flips the direction
    assert probability_of_improvement([[0, 0]], [[0, 4]], higher=False)[0] == pytest.approx(0.75)
    p, lo, hi = probability_of_improvement([[0.9, 1.0, 0.8]], [[0.1, 0.95, 0.2]])
    assert p == pytest.approx(7 / 9) and lo <= p <= hi
    assert probability_of_improvement([[]], [[1.0]]) is None


def test_intervals_resample_training_seeds_then_episodes():
    # two seeds whose episodes never vary: resampling episodes alone would give the point 0.5;
    # resampling seeds first also draws (0, 0) and (1, 1), each with probability 1/4
    p, lo, hi = iqm_interval([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert p == pytest.approx(0.5) and (lo, hi) == (0.0, 1.0)
    # A's seeds straddle B's: P(A better) spans the whole range once seeds are resampled
    q, qlo, qhi = probability_of_improvement([[0.0, 0.0], [2.0, 2.0]], [[1.0, 1.0]])
    assert q == pytest.approx(0.5) and (qlo, qhi) == (0.0, 1.0)


def test_resample_draws_whole_seeds_of_their_own_size():
    data = [np.array([1.0, 1.0]), np.array([5.0, 5.0, 5.0])]
    draws = resample_runs(data, 500, np.random.default_rng(1))
    assert draws.shape == (500, 2 * 3)
    for row in draws:
        seeds = [row[i * 3 : (i + 1) * 3] for i in range(2)]
        for s in seeds:  # each block is one seed's episodes: two 1s, or three 5s, padded with NaN
            finite = s[np.isfinite(s)]
            assert finite.tolist() in ([1.0, 1.0], [5.0, 5.0, 5.0])
    assert {tuple(np.isfinite(r).sum() for r in [row]) for row in draws} == {(4,), (5,), (6,)}


def test_nan_iqm_equals_trim_mean_on_the_finite_entries():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(50, 13))
    x[rng.random(x.shape) < 0.3] = np.nan
    expected = [stats.trim_mean(r[np.isfinite(r)], 0.25) for r in x]
    assert _nan_iqm(x) == pytest.approx(expected)
