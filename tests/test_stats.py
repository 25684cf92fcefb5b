"""nsrl's statistics agree with rliable's on a fixed score table: the IQM, the 95% bootstrap
intervals of the mean and the IQM, a stratified interval, and the probability of improvement."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

from nsrl.experiments import stats

# Ten seeds of two agents on one task (a score table as nsrl aggregate reads it).
A = np.array([1.2, 0.4, 2.9, 1.8, -0.3, 2.2, 1.1, 0.9, 3.4, 1.6])
B = np.array([0.3, -0.8, 1.5, 0.2, 0.9, -1.1, 0.6, 0.1, 1.2, -0.4])


def rliable_intervals(x: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        _, ci = rly.get_interval_estimates(
            {"x": x[:, None]}, lambda s: np.array([metrics.aggregate_mean(s), metrics.aggregate_iqm(s)]),
            reps=10000, random_state=np.random.RandomState(0))
    return ci["x"]  # rows: low, high; columns: mean, IQM


@pytest.mark.parametrize("x", [A, B], ids=["A", "B"])
def test_intervals_and_iqm_match_rliable(x):
    theirs = rliable_intervals(x)
    width = theirs[1] - theirs[0]
    assert stats.iqm(x) == pytest.approx(metrics.aggregate_iqm(x[:, None]))
    for col, statistic in enumerate(("mean", "iqm")):
        lo, hi = stats.interval(x, statistic)
        # Two bootstraps with their own random draws: the limits agree to a few % of the width.
        assert lo == pytest.approx(theirs[0, col], abs=0.05 * width[col])
        assert hi == pytest.approx(theirs[1, col], abs=0.05 * width[col])


def test_probability_of_improvement_matches_rliable():
    assert stats.probability_of_improvement(A, B) == pytest.approx(
        metrics.probability_of_improvement(A[:, None], B[:, None]))
    assert stats.probability_of_improvement(A, A) == pytest.approx(0.5)
    assert stats.probability_of_improvement([2.0, 3.0], [0.0, 1.0]) == 1.0


def test_stratified_interval_of_a_difference_of_means_holds_the_difference():
    def diff(a, b, axis=-1):
        return np.mean(a, axis=axis) - np.mean(b, axis=axis)

    lo, hi = stats.stratified_interval([A, B], diff)
    assert lo < A.mean() - B.mean() < hi and lo > 0  # A is ahead of B on this table
    assert all(np.isnan(stats.stratified_interval([A, B[:1]], diff)))
    assert stats.interval([1.0, 1.0, 1.0]) == [1.0, 1.0] and all(np.isnan(stats.interval([2.0])))


def test_curve_band_bootstraps_each_bin_over_the_seeds_that_have_it():
    curves = np.array([[np.nan, 1.0, 2.0], [5.0, 2.0, 3.0], [0.0, 1.5, 2.2]])  # seed 0 starts late
    mean, lo, hi = stats.curve_band(curves)
    assert mean[0] == 2.5 and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    assert np.all(lo <= mean) and np.all(mean <= hi) and lo[0] == 0.0 and hi[0] == 5.0
    one = stats.curve_band(curves[:1])
    assert np.all(np.isnan(one[1][1:]))


def test_a_paired_interval_keeps_each_seeds_runs_together():
    # B2 follows A seed by seed, 0.3 lower: unpaired, the seeds' spread hides the gap; paired, it shows.
    noise = np.array([0.05, -0.1, 0.0, 0.1, -0.05, 0.02, -0.02, 0.08, -0.08, 0.0])
    b2 = A - 0.3 + noise

    def diff(a, b, axis=-1):
        return np.mean(a, axis=axis) - np.mean(b, axis=axis)

    unpaired = stats.stratified_interval([A, b2], diff)
    paired = stats.paired_interval([A, b2], diff)
    assert unpaired[0] < 0 < unpaired[1]
    assert 0 < paired[0] < 0.3 < paired[1] < 0.5
    # The paired interval of a difference of means is the interval of the per-seed differences.
    per_seed = stats.interval(A - b2)
    assert paired == pytest.approx(per_seed, abs=0.05 * (per_seed[1] - per_seed[0]))
    assert all(np.isnan(stats.paired_interval([A, b2[:5]], diff)))  # not one seed per entry
    assert stats.paired_interval([A, A + 1.0], diff) == pytest.approx([-1.0, -1.0])  # one gap on every seed


def test_the_vectorised_probability_of_improvement_is_the_plain_one():
    assert stats.poi_statistic(A, B) == pytest.approx(stats.probability_of_improvement(A, B))
    batch = np.stack([A, B, A[::-1]])
    assert stats.poi_statistic(batch, batch[::-1]).tolist() == pytest.approx(
        [stats.probability_of_improvement(x, y) for x, y in zip(batch, batch[::-1], strict=True)])


def test_performance_profile_matches_rliable():
    cells = [A, B]  # two tasks, ten runs each
    taus = np.linspace(-1.5, 3.5, 21)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        theirs, theirs_ci = rly.create_performance_profile(
            {"x": np.stack(cells, axis=1)}, taus, reps=5000)
    point, lo, hi = stats.performance_profile(cells, taus)
    assert point == pytest.approx(theirs["x"])
    assert np.all(lo <= point + 1e-12) and np.all(point <= hi + 1e-12)
    # Both bootstraps resample each task's runs on their own; their draws differ, so a band's
    # limits agree to within a couple of runs' share (0.05 per run of a task of 10, over 2 tasks).
    assert lo == pytest.approx(theirs_ci["x"][0], abs=0.051)
    assert hi == pytest.approx(theirs_ci["x"][1], abs=0.051)
