"""Statistics over seeds and tasks: aligned mean curves, Student-t intervals, IQM with bootstrap.

- :func:`aggregate`: the seeds of one metric aligned on a common step grid (the curves);
- :func:`pooled_curve`: the runs of several tasks aligned the same way, their IQM and
  interquartile range per step (the aggregate curves);
- :func:`ci95_halfwidth`: the 95 % Student-t interval for a mean over seeds (``scipy.stats.t``);
- :func:`iqm` and :func:`iqm_interval`: the interquartile mean over runs × tasks and its
  stratified-bootstrap interval (``rliable``; Agarwal et al., "Deep Reinforcement Learning at
  the Edge of the Statistical Precipice", NeurIPS 2021), the field's standard for reporting
  few seeds on several tasks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

from coxq_torchrl.analysis.runs import Series

__all__ = [
    "BANDS",
    "Aggregate",
    "PooledCurve",
    "aggregate",
    "ci95_halfwidth",
    "iqm",
    "iqm_interval",
    "pooled_curve",
    "t_quantile_975",
]

BANDS = {"minmax": "min–max over seeds", "std": "mean ± std over seeds"}


@dataclass(frozen=True)
class Aggregate:
    """Seeds of one metric aligned on a common step grid (see :func:`aggregate`).

    Examples:
        >>> agg = aggregate([(np.array([0.0, 1.0]), np.array([1.0, 3.0]))])
        >>> agg.n, agg.mean.tolist()
        (1, [1.0, 3.0])
    """

    steps: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n: int
    band: str


def _align(series: Sequence[Series]) -> tuple[np.ndarray, np.ndarray]:
    """The common grid of :func:`aggregate` and the series interpolated onto it (n × grid)."""
    if not series:
        raise ValueError("no series to aggregate")
    cleaned = []
    for steps, values in series:
        steps, values = np.asarray(steps, dtype=np.float64), np.asarray(values, dtype=np.float64)
        if steps.shape != values.shape or steps.ndim != 1:
            raise ValueError(f"steps and values must be 1-d and equal length: {steps.shape}, "
                             f"{values.shape}")
        if not steps.size:
            raise ValueError("an empty series")
        order = np.argsort(steps, kind="stable")
        cleaned.append((steps[order], values[order]))
    start = max(s[0] for s, _ in cleaned)
    stop = min(s[-1] for s, _ in cleaned)
    if start > stop:
        raise ValueError(f"the seeds' step ranges do not overlap (latest start {start:g} > "
                         f"earliest end {stop:g})")
    grid = np.unique(np.concatenate([s[(s >= start) & (s <= stop)] for s, _ in cleaned]))
    stacked = np.stack([np.interp(grid, s, v) for s, v in cleaned])
    return grid, stacked


def aggregate(series: Sequence[Series], band: str = "minmax") -> Aggregate:
    """Mean and band over seeds, aligned on a common step grid.

    The grid is the union of the seeds' steps within the range every seed covers
    (largest first step to smallest last step); each seed is linearly interpolated onto it
    (``np.interp``, no extrapolation), so every point is a mean over all n seeds.

    Args:
        series: one ``(steps, values)`` pair per seed, steps increasing.
        band: ``"minmax"`` (lower/upper = min/max over seeds) or ``"std"`` (mean ± population
            std, ``ddof=0``).

    Returns:
        the :class:`Aggregate`.

    Raises:
        ValueError: no series, an empty series, an unknown band, or seeds whose step ranges
            do not overlap.

    Examples:
        >>> a = (np.array([0.0, 10.0]), np.array([0.0, 10.0]))
        >>> b = (np.array([0.0, 5.0, 10.0, 20.0]), np.array([2.0, 2.0, 2.0, 9.0]))
        >>> agg = aggregate([a, b])
        >>> agg.steps.tolist(), agg.mean.tolist(), agg.lower.tolist(), agg.upper.tolist()
        ([0.0, 5.0, 10.0], [1.0, 3.5, 6.0], [0.0, 2.0, 2.0], [2.0, 5.0, 10.0])
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    grid, stacked = _align(series)
    mean = stacked.mean(axis=0)
    if band == "minmax":
        lower, upper = stacked.min(axis=0), stacked.max(axis=0)
    else:
        std = stacked.std(axis=0)
        lower, upper = mean - std, mean + std
    return Aggregate(steps=grid, mean=mean, lower=lower, upper=upper, n=len(stacked), band=band)


@dataclass(frozen=True)
class PooledCurve:
    """Runs of one method on several tasks on a common step grid (see :func:`pooled_curve`).

    Examples:
        >>> curve = pooled_curve([(np.array([0.0, 1.0]), np.array([v, v])) for v in (1, 2, 3, 9)])
        >>> curve.n, curve.iqm.tolist(), curve.q25.tolist(), curve.q75.tolist()
        (4, [2.5, 2.5], [1.75, 1.75], [4.5, 4.5])
    """

    steps: np.ndarray
    iqm: np.ndarray
    q25: np.ndarray
    q75: np.ndarray
    n: int


def pooled_curve(series: Sequence[Series]) -> PooledCurve:
    """Per step, the IQM and the 25th-75th percentiles of runs pooled over tasks.

    The runs are aligned as in :func:`aggregate` (the union of their steps within the range
    all of them cover, linear interpolation). At each step the IQM is the mean of the values
    left after cutting 25 % from each end (``scipy.stats.trim_mean``, the statistic of
    :func:`iqm`); the band is the interquartile range (``np.percentile``, linear), the range
    the IQM averages over. Each run's values must already be on a scale shared by the tasks
    (cost / D, a normalised return).

    Raises:
        ValueError: as :func:`aggregate`.
    """
    grid, stacked = _align(series)
    return PooledCurve(steps=grid, iqm=sps.trim_mean(stacked, 0.25, axis=0),
                       q25=np.percentile(stacked, 25, axis=0),
                       q75=np.percentile(stacked, 75, axis=0), n=len(stacked))


# ---------------------------------------------------------------------------- t-intervals
def t_quantile_975(df: int) -> float:
    """``t_{0.975, df}``, the two-sided 95 % quantile of Student's t with ``df`` >= 1.

    Examples:
        >>> round(t_quantile_975(1), 6), round(t_quantile_975(9), 6)
        (12.706205, 2.262157)
    """
    if isinstance(df, bool) or not isinstance(df, int | np.integer) or df < 1:
        raise ValueError(f"df must be an integer >= 1, got {df!r}")
    return float(sps.t.ppf(0.975, df))


def ci95_halfwidth(values: Sequence[float] | np.ndarray) -> float:
    """Half-width of the two-sided 95 % Student-t confidence interval for the mean.

    ``t_{0.975, n-1} · s / √n`` with ``s`` the sample std (``ddof=1``) of the ``n`` values; the
    interval is ``mean ± half-width``. NaN for fewer than two values.

    Examples:
        >>> round(ci95_halfwidth([1.0, 2.0, 3.0]), 6)  # t_{0.975, 2} · 1 / √3
        2.484138
    """
    arr = np.asarray(values, dtype=np.float64)
    n = arr.size
    if n < 2:
        return math.nan
    return float(t_quantile_975(n - 1) * arr.std(ddof=1) / math.sqrt(n))


# ---------------------------------------------------------------------------- IQM (rliable)
def _scores(scores: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim != 2 or not arr.size:
        raise ValueError(f"scores must be a non-empty (runs × tasks) matrix, got shape "
                         f"{arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"scores must be finite, got {arr.tolist()}")
    return arr


def iqm(scores: np.ndarray | Sequence[Sequence[float]]) -> float:
    """The interquartile mean of every score of a (runs × tasks) matrix.

    The mean of the scores left after cutting ``⌊n/4⌋`` from each end of the sorted ``n``
    scores (``rliable.metrics.aggregate_iqm``, a 25 % trimmed mean over runs and tasks).

    Examples:
        >>> iqm([[1.0, 100.0], [2.0, 3.0], [4.0, -50.0], [5.0, 6.0]])  # mean of 2, 3, 4, 5
        3.5
    """
    from rliable import metrics

    return float(metrics.aggregate_iqm(_scores(scores)))


def iqm_interval(scores: np.ndarray | Sequence[Sequence[float]], *, reps: int = 2000,
                 confidence: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """The IQM and its stratified-bootstrap percentile interval (``rliable``).

    Each of the ``reps`` resamples draws, within every task (column) separately, as many runs
    as it has with replacement (``rliable.library.StratifiedBootstrap``, runs only), and the
    interval is the ``(1 ± confidence) / 2`` percentiles of the resampled IQMs.

    Args:
        scores: a (runs × tasks) matrix, one row per seed.
        reps: bootstrap resamples (>= 1). arch resamples in a Python loop, about a
            millisecond each; Efron and Tibshirani advise at least 1000 for percentile
            intervals.
        confidence: the interval's coverage, in (0, 1).
        seed: seeds the resampling, so the interval is reproducible.

    Returns:
        ``(iqm, low, high)``.

    Raises:
        ValueError: a bad ``scores``, ``reps``, ``confidence`` or ``seed``.

    Examples:
        >>> point, low, high = iqm_interval([[1.0], [2.0], [3.0], [4.0]], reps=200, seed=1)
        >>> point, bool(low <= point <= high)
        (2.5, True)
    """
    arr = _scores(scores)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    from rliable import library, metrics

    # rliable 1.2's StratifiedBootstrap draws with the global np.random (it ignores its
    # random_state argument), so the seed goes there and the caller's global state is restored.
    saved = np.random.get_state()
    try:
        np.random.seed(seed)
        points, intervals = library.get_interval_estimates(
            {"scores": arr}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
            confidence_interval_size=confidence)
    finally:
        np.random.set_state(saved)
    low, high = intervals["scores"][:, 0]
    return float(points["scores"][0]), float(low), float(high)
