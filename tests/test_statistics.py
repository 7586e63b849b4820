"""IQM, stratified-bootstrap intervals and the probability of improvement, against hand values."""

import numpy as np
import pytest

from fisher_rl.eval.statistics import iqm, iqm_interval, probability_of_improvement


def test_iqm_is_the_mean_of_the_middle_half():
    # 1..8: the middle half is 3, 4, 5, 6
    assert iqm([[1, 2, 3, 4], [5, 6, 7, 8]]) == pytest.approx(4.5)
    assert iqm([[1.0, 100.0, 2.0, 3.0]]) == pytest.approx(2.5)  # the outlier and the lowest run trimmed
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
