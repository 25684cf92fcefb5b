"""The one place nsrl computes interval estimates over seeds, on scipy's maintained routines.

The methods are rliable's (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical
Precipice"): the interquartile mean (IQM), percentile-bootstrap 95% intervals over runs, a
stratified bootstrap where a statistic combines several groups (each group's seeds resampled on
their own), and the probability of improvement ``P(X > Y) + P(X = Y) / 2``. ``scipy.stats.bootstrap``
does the resampling (vectorised: rliable's own bootstrap, through ``arch``, takes about a second
per group at these sizes); ``tests/test_stats.py`` checks the intervals and the probability of
improvement against rliable's on a fixed score table.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy import stats as sps

#: Bootstrap resamples per interval (rliable's default is 50000; 5000 leaves the 2.5% and 97.5%
#: quantiles within about 1% of the interval's width of their limit at these sample sizes).
REPS = 5000
CONFIDENCE = 0.95


def iqm(x: Sequence[float] | np.ndarray, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: ``int(0.25 n)`` scores cut from each end, then the mean (rliable's
    ``aggregate_iqm`` for one task)."""
    return sps.trim_mean(np.asarray(x, dtype=np.float64), 0.25, axis=axis)


#: The statistics :func:`interval` takes, each vectorised over ``axis``.
STATISTICS: dict[str, Callable[..., Any]] = {"mean": np.mean, "iqm": iqm}


def interval(x: Sequence[float] | np.ndarray, statistic: str = "mean", seed: int = 0) -> list[float]:
    """95% percentile-bootstrap interval of ``statistic`` (``mean`` or ``iqm``) over the entries of
    ``x`` (the seeds' scores, or per-seed paired differences); NaN with fewer than 2 entries or a
    NaN among them (drop those first where that is meant), ``[x, x]`` when all are equal."""
    a = np.asarray(x, dtype=np.float64)
    if len(a) < 2 or np.isnan(a).any():
        return [math.nan, math.nan]
    if np.all(a == a[0]):
        return [float(a[0]), float(a[0])]
    res = sps.bootstrap((a,), STATISTICS[statistic], n_resamples=REPS, confidence_level=CONFIDENCE,
                        method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def stratified_interval(
    groups: Sequence[np.ndarray], statistic: Callable[..., np.ndarray], seed: int = 0
) -> list[float]:
    """95% percentile interval of ``statistic(*groups)`` under the stratified bootstrap: each
    group's seeds are resampled on their own. ``statistic`` takes one array per group and an
    ``axis`` keyword (vectorised over resamples). NaN where a group has fewer than 2 seeds."""
    samples = tuple(np.asarray(g, dtype=np.float64) for g in groups)
    if not samples or min(len(g) for g in samples) < 2:
        return [math.nan, math.nan]
    with np.errstate(divide="ignore", invalid="ignore"):
        res = sps.bootstrap(samples, statistic, n_resamples=REPS, confidence_level=CONFIDENCE,
                            method="percentile", vectorized=True, paired=False,
                            rng=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def paired_interval(
    groups: Sequence[np.ndarray], statistic: Callable[..., np.ndarray], seed: int = 0
) -> list[float]:
    """95% percentile interval of ``statistic(*groups)`` under the paired bootstrap: entry ``k`` of
    every group is the same seed, and a resample draws seeds, so it keeps each seed's runs
    together. ``statistic`` as for :func:`stratified_interval`. NaN with fewer than 2 seeds, the
    point itself when every seed gives the same statistic."""
    samples = tuple(np.asarray(g, dtype=np.float64) for g in groups)
    if not samples or len(samples[0]) < 2 or any(len(g) != len(samples[0]) for g in samples):
        return [math.nan, math.nan]
    if all(np.all(g == g[0]) for g in samples):
        with np.errstate(divide="ignore", invalid="ignore"):
            v = float(statistic(*samples, axis=-1))
        return [v, v]
    with np.errstate(divide="ignore", invalid="ignore"):
        res = sps.bootstrap(samples, statistic, n_resamples=REPS, confidence_level=CONFIDENCE,
                            method="percentile", vectorized=True, paired=True,
                            rng=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def poi_statistic(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """:func:`probability_of_improvement` vectorised over leading axes (``axis`` holds the runs)."""
    a = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    b = np.moveaxis(np.asarray(y, dtype=np.float64), axis, -1)
    gt = (a[..., :, None] > b[..., None, :]).mean(axis=(-1, -2))
    eq = (a[..., :, None] == b[..., None, :]).mean(axis=(-1, -2))
    return gt + 0.5 * eq


def performance_profile(
    cells: Sequence[np.ndarray], taus: np.ndarray, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rliable's performance profile: the fraction of runs whose score is above each ``tau``, over all
    runs of all ``cells`` (each cell, a task, weighs the same), with a 95% stratified-bootstrap band
    (each cell's runs resampled on their own). Returns ``(fraction, lo, hi)``, one value per tau."""
    taus = np.asarray(taus, dtype=np.float64)
    rng = np.random.default_rng(seed)
    point = np.mean([(np.asarray(c)[:, None] > taus).mean(axis=0) for c in cells], axis=0)
    reps = np.zeros((REPS, len(taus)))
    for c in cells:
        c = np.asarray(c, dtype=np.float64)
        draw = c[rng.integers(0, len(c), size=(REPS, len(c)))]  # (REPS, n)
        reps += (draw[:, :, None] > taus).mean(axis=1)
    reps /= len(cells)
    alpha = (1 - CONFIDENCE) / 2
    return point, np.quantile(reps, alpha, axis=0), np.quantile(reps, 1 - alpha, axis=0)


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """``P(X > Y) + P(X = Y) / 2`` over the runs of X and Y (rliable's probability of improvement
    for one task: the Mann-Whitney U statistic over ``n m``)."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        return math.nan
    return float(sps.mannwhitneyu(a, b, alternative="two-sided").statistic / (len(a) * len(b)))


def curve_band(curves_KT: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean learning curve over K seeds and its 95% percentile-bootstrap band, per bin (NaN bins,
    before a run's first episode, are left out of that bin's mean; one seed gives no band)."""
    arr = np.asarray(curves_KT, dtype=np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(arr, axis=0)
    lo, hi = np.full_like(mean, np.nan), np.full_like(mean, np.nan)
    # Bins where the same seeds have data are bootstrapped together, over those seeds only.
    have = ~np.isnan(arr)
    for pattern in {tuple(col) for col in have.T}:
        rows = np.flatnonzero(pattern)
        cols = np.flatnonzero((pattern == have.T).all(axis=1))
        if len(rows) < 2:
            continue
        part = arr[np.ix_(rows, cols)]
        if np.all(part == part[:1]):
            lo[cols], hi[cols] = part[0], part[0]
            continue
        res = sps.bootstrap((part,), np.mean, n_resamples=REPS, confidence_level=CONFIDENCE,
                            method="percentile", vectorized=True, axis=0, rng=np.random.default_rng(seed))
        lo[cols], hi[cols] = res.confidence_interval.low, res.confidence_interval.high
    return mean, lo, hi
