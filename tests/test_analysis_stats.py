"""coxq_torchrl.analysis.stats: Student-t intervals (scipy.stats), IQM and its stratified
bootstrap interval (rliable), against hand-computed values."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from coxq_torchrl.analysis.stats import (
    ci95_halfwidth,
    iqm,
    iqm_interval,
    pooled_curve,
    t_quantile_975,
)


def test_t_interval_hand_computed():
    # 10 12 14 16: mean 13, s = √(20 / 3), t_{0.975, 3} = 3.182446 (printed tables)
    assert ci95_halfwidth([10, 12, 14, 16]) == pytest.approx(
        3.182446 * math.sqrt(20 / 3) / 2, rel=1e-6)
    # the same interval as scipy's own t.interval around the mean with the standard error
    values = np.array([0.3, 1.7, 2.2, 5.0, 4.1])
    low, high = sps.t.interval(0.95, df=4, loc=values.mean(), scale=sps.sem(values))
    assert ci95_halfwidth(values) == pytest.approx((high - low) / 2, rel=1e-12)
    assert t_quantile_975(3) == pytest.approx(3.182446, abs=1e-6)


def test_iqm_hand_computed():
    # 8 scores: cut 2 at each end of -50 1 2 3 4 5 6 100, mean of 2 3 4 5
    assert iqm([[1.0, 100.0], [2.0, 3.0], [4.0, -50.0], [5.0, 6.0]]) == 3.5
    # 5 scores: cut ⌊5/4⌋ = 1 at each end, mean of 2 3 4
    assert iqm([[1.0], [2.0], [3.0], [4.0], [100.0]]) == 3.0
    assert iqm([[7.0]]) == 7.0


def test_iqm_rejects_bad_scores():
    with pytest.raises(ValueError, match=r"scores must be a non-empty \(runs × tasks\) matrix, "
                                         r"got shape \(3,\)"):
        iqm([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="got shape"):
        iqm(np.empty((0, 2)))
    with pytest.raises(ValueError, match=r"scores must be finite, got \[\[1.0\], \[nan\]\]"):
        iqm([[1.0], [math.nan]])


def test_bootstrap_interval_hand_computed():
    # Two runs of one task: the resamples are (0,0), (0,1), (1,0), (1,1) with IQMs 0, ½, ½, 1,
    # so the 2.5 % and 97.5 % percentiles are 0 and 1.
    assert iqm_interval([[0.0], [1.0]], reps=2000, seed=0) == (0.5, 0.0, 1.0)
    # Stratified by task: task 0 keeps values in {0, 1}, task 1 in {10, 11}; the IQM of the four
    # is (max of task 0's pair + min of task 1's pair) / 2, each extreme with probability 3/16.
    point, low, high = iqm_interval([[0.0, 10.0], [1.0, 11.0]], reps=4000, seed=0)
    assert (point, low, high) == (5.5, 5.0, 6.0)
    # One run per task: every resample is the data itself.
    assert iqm_interval([[2.0, 4.0]], reps=50) == (3.0, 3.0, 3.0)


def test_bootstrap_interval_contains_the_iqm_and_is_reproducible():
    rng = np.random.default_rng(3)
    scores = rng.normal(size=(10, 3)) + np.array([0.0, 5.0, -2.0])
    state = np.random.get_state()
    first = iqm_interval(scores, reps=500, seed=7)
    again = iqm_interval(scores, reps=500, seed=7)
    other = iqm_interval(scores, reps=500, seed=8)
    point, low, high = first
    assert point == pytest.approx(iqm(scores))
    assert low < point < high
    assert again == first and other != first
    # the caller's global numpy state is left as it was
    after = np.random.get_state()
    assert after[0] == state[0] and (after[1] == state[1]).all() and after[2:] == state[2:]
    narrow = iqm_interval(scores, reps=500, seed=7, confidence=0.5)
    assert low < narrow[1] < narrow[2] < high


@pytest.mark.parametrize("kwargs, match", [
    ({"reps": 0}, r"reps must be an integer >= 1, got 0"),
    ({"reps": 2.5}, r"reps must be an integer >= 1, got 2.5"),
    ({"confidence": 1.0}, r"confidence must be in \(0, 1\), got 1.0"),
    ({"seed": -1}, r"seed must be an integer >= 0, got -1"),
])
def test_bootstrap_rejects_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        iqm_interval([[1.0], [2.0]], **kwargs)


def test_pooled_curve_iqm_and_quartiles_hand_computed():
    # four runs on different grids: aligned on 0..10 (the range all cover), at 0, 5 and 10
    runs = [(np.array([0.0, 10.0]), np.array([0.0, 10.0])),       # 0, 5, 10
            (np.array([0.0, 5.0, 10.0]), np.array([1.0, 1.0, 1.0])),  # 1, 1, 1
            (np.array([0.0, 10.0, 20.0]), np.array([2.0, 4.0, 99.0])),  # 2, 3, 4
            (np.array([0.0, 10.0]), np.array([100.0, 100.0]))]     # 100, 100, 100
    curve = pooled_curve(runs)
    assert curve.steps.tolist() == [0.0, 5.0, 10.0] and curve.n == 4
    # sorted values per step: 0 1 2 100 | 1 3 5 100 | 1 4 10 100. IQM of four values: the mean
    # of the middle two. Quartiles (linear): positions 0.75 and 2.25 of the sorted four.
    assert curve.iqm.tolist() == [1.5, 4.0, 7.0]
    assert curve.q25.tolist() == [0.75, 1 + 0.75 * 2, 1 + 0.75 * 3]
    assert curve.q75.tolist() == [2 + 0.25 * 98, 5 + 0.25 * 95, 10 + 0.25 * 90]
    # the IQM of a step is the rliable statistic of that step's values
    assert curve.iqm[1] == iqm([[5.0], [1.0], [3.0], [100.0]])
    with pytest.raises(ValueError, match="step ranges do not overlap"):
        pooled_curve([(np.array([0.0, 1.0]), np.zeros(2)), (np.array([2.0, 3.0]), np.zeros(2))])
    with pytest.raises(ValueError, match="no series"):
        pooled_curve([])
