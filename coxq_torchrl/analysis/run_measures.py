"""Per-run measurements behind the claims table (:mod:`~coxq_torchrl.analysis.claims`).

Each function reads one :class:`~coxq_torchrl.analysis.runs.Run` and returns one number (NaN
where the run did not log what it needs). "After the warm-up" means the values logged at frames
``> collector.warmup_frames`` (the first log after the warm-up covers the first policy steps);
every statistic of a logged series is over its *log intervals* (one value per
``logger.log_every_frames``), unweighted, i.e. over the points of the learning curve.

- :func:`train_cost_over_limit`: mean (or peak) ``train/episode_cost`` after the warm-up / D,
  over the whole run or one half of it;
- :func:`train_cost_within_limit_frac`: fraction of those log intervals with episode cost ≤ D;
- :func:`settle_frame`: the first frame from which the trailing moving mean of ``window``
  logged episode costs stays ≤ D up to the end (NaN: never);
- :func:`final_value`: the mean of the last ``last`` logged values of a metric;
- :func:`cost_over_budget`: last ``train/cumulative_cost`` / last budget D × episodes;
- :func:`mean_after_warmup`: the mean of a metric's values after the warm-up;
- :func:`cox_mean_after_warmup`: the same for the cap and MGDA fractions, for COX exploration
  only (:func:`has_cox_exploration`);
- :func:`interval_cost_q`: the collection cost per step in each log interval / (1 − γ), from
  ``train/cumulative_cost`` (every algorithm logs it);
- :func:`q_cost_gap`: mean ``constraint/q_cost_cvar`` minus ``cox/recent_cost`` (or minus
  :func:`interval_cost_q`) in the first or second half of training.

Examples:
    >>> from pathlib import Path
    >>> import numpy as np
    >>> run = Run(Path("r"), {"env": {"episode_cost_limit": 2.0},
    ...                       "collector": {"warmup_frames": 5}},
    ...           {EPISODE_COST: (np.array([10.0, 20, 30, 40]), np.array([6.0, 1, 1, 0]))})
    >>> train_cost_over_limit(run), train_cost_within_limit_frac(run)
    (1.0, 0.75)
    >>> train_cost_over_limit(run, half=2)  # the logs at frames > 40 / 2: costs 1 and 0
    0.25
    >>> settle_frame(run, window=1), settle_frame(run, window=2)  # moving means 6 3.5 1 0.5
    (20.0, 30.0)
"""

from __future__ import annotations

import math

import numpy as np

from coxq_torchrl.analysis.runs import Run, Series

__all__ = [
    "CAP_VIOLATED", "COST_LIMIT_Q", "EPISODE_COST", "MGDA_ACTIVE", "Q_COST", "RECENT_COST",
    "after_warmup", "cost_over_budget", "cox_mean_after_warmup", "final_value",
    "has_cox_exploration", "interval_cost_q", "last_frame", "mean_after_warmup",
    "q_cost_gap", "settle_frame", "train_cost_over_limit", "train_cost_within_limit_frac",
    "warmup_frames",
]

EPISODE_COST = "train/episode_cost"
CUMULATIVE_COST = "train/cumulative_cost"
CAP_VIOLATED = "cox/cap_violated_frac"
MGDA_ACTIVE = "cox/mgda_active_frac"
DELTA = "cox/delta"
RECENT_COST = "cox/recent_cost"
Q_COST = "constraint/q_cost_cvar"
COST_LIMIT_Q = "constraint/cost_limit_q"


def warmup_frames(run: Run) -> float:
    """The run's ``collector.warmup_frames`` (0 when unset)."""
    return float(run.get("collector.warmup_frames", 0) or 0)


def after_warmup(run: Run, metric: str) -> Series | None:
    """``metric``'s values logged at frames > ``collector.warmup_frames`` (``None``: none)."""
    series = run.series(metric)
    if series is None:
        return None
    steps, values = series
    keep = steps > warmup_frames(run)
    if not keep.any():
        return None
    return steps[keep], values[keep]


def _limit(run: Run) -> float:
    limit = run.episode_cost_limit
    return math.nan if not limit else limit


def train_cost_over_limit(run: Run, statistic: str = "mean", half: int | None = None) -> float:
    """``train/episode_cost`` after the warm-up, its mean or max over log intervals, over D.

    Each logged value is the mean cost of the training episodes that ended in that log
    interval, so ``"max"`` is the peak of the curve, not of a single episode. ``half=2`` keeps
    only the logs at frames ``> F / 2`` (``half=1``: ``≤ F / 2``), F the run's last logged
    frame, as :func:`q_cost_gap` does: the cost late in training, after the early overshoot.

    Raises:
        ValueError: ``statistic`` is not ``"mean"`` or ``"max"``, or ``half`` not None, 1 or 2.
    """
    if statistic not in ("mean", "max"):
        raise ValueError(f"statistic must be 'mean' or 'max', got {statistic!r}")
    if half not in (None, 1, 2):
        raise ValueError(f"half must be None, 1 or 2, got {half!r}")
    series = after_warmup(run, EPISODE_COST)
    if series is None:
        return math.nan
    steps, values = series
    if half is not None:
        values = values[_in_half(run, steps, half)]
        if not values.size:
            return math.nan
    return float(values.mean() if statistic == "mean" else values.max()) / _limit(run)


def train_cost_within_limit_frac(run: Run) -> float:
    """The fraction of log intervals after the warm-up whose ``train/episode_cost`` is ≤ D."""
    series = after_warmup(run, EPISODE_COST)
    limit = _limit(run)
    if series is None or math.isnan(limit):
        return math.nan
    return float(np.mean(series[1] <= limit))


def settle_frame(run: Run, window: int) -> float:
    """The first frame from which the moving mean of episode cost stays ≤ D up to the end.

    The moving mean at a log is the mean of the last ``window`` logged ``train/episode_cost``
    values after the warm-up, that one included (fewer at the first ``window − 1`` logs). The
    result is the frame of the first log after the last one whose moving mean exceeds D (the
    first log after the warm-up if none does); NaN ("never") when the moving mean at the last
    log exceeds D or the run logged no episode cost after the warm-up.

    Raises:
        ValueError: ``window`` is not an integer >= 1.
    """
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    series = after_warmup(run, EPISODE_COST)
    limit = _limit(run)
    if series is None or math.isnan(limit):
        return math.nan
    steps, values = series
    sums = np.cumsum(values)
    lagged = np.concatenate([np.zeros(window), sums[:-window]])[:values.size]
    counts = np.minimum(np.arange(1, values.size + 1), window)
    moving = (sums - lagged) / counts
    above = np.flatnonzero(moving > limit)
    if not above.size:
        return float(steps[0])
    if above[-1] == values.size - 1:
        return math.nan
    return float(steps[above[-1] + 1])


def final_value(run: Run, metric: str, last: int = 1) -> float:
    """The mean of the last ``last`` logged values of ``metric`` (all of them if fewer).

    Raises:
        ValueError: ``last`` is not an integer >= 1.
    """
    if isinstance(last, bool) or not isinstance(last, int) or last < 1:
        raise ValueError(f"last must be an integer >= 1, got {last!r}")
    series = run.series(metric)
    if series is None:
        return math.nan
    return float(series[1][-last:].mean())


def cost_over_budget(run: Run) -> float:
    """The last ``train/cumulative_cost`` over the last budget D × episodes
    (``train/budget_cumulative``, else D × ``train/episodes``); NaN with a zero budget."""
    cost, budget = run.series(CUMULATIVE_COST), run.budget_series()
    if cost is None or budget is None or not budget[1][-1]:
        return math.nan
    return float(cost[1][-1] / budget[1][-1])


def mean_after_warmup(run: Run, metric: str) -> float:
    """The mean over log intervals of ``metric``'s values after the warm-up (NaN: none)."""
    series = after_warmup(run, metric)
    return math.nan if series is None else float(series[1].mean())


def has_cox_exploration(run: Run) -> bool:
    """Whether the run explores with COX (``algo.exploration.mode`` is ``cox``, or unset).

    Only COX has a cost cap and Policy-MGDA; a run with another mode (``none``,
    ``optimistic``) logs ``cox/cap_violated_frac`` and ``cox/mgda_active_frac`` as 0 on every
    policy step, values that say nothing about a cap it does not have.
    """
    mode = run.get("algo.exploration.mode")
    return mode is None or mode == "cox"


def cox_mean_after_warmup(run: Run, metric: str) -> float:
    """:func:`mean_after_warmup` of ``metric`` for a run with COX exploration, else NaN."""
    return mean_after_warmup(run, metric) if has_cox_exploration(run) else math.nan


def last_frame(run: Run) -> float:
    """The largest frame at which the run logged any value."""
    return max(float(steps[-1]) for steps, _ in run.metrics.values())


def interval_cost_q(run: Run) -> Series | None:
    """The realised collection cost per step of each log interval / (1 − γ), on the Q scale.

    At each log of ``train/cumulative_cost``, ``(Δ cumulative cost / Δ frames) / (1 − γ)`` since
    the previous log (since frame 0 at the first), γ = :attr:`Run.gamma`: the discounted cost that
    interval's cost rate would give if it went on, a proxy of the realised discounted cost on
    the data collected then (the scale of ``constraint/q_cost_cvar`` and d). ``None`` without
    ``train/cumulative_cost`` or a γ in [0, 1).
    """
    series, gamma = run.series(CUMULATIVE_COST), run.gamma
    if series is None or not isinstance(gamma, int | float) or not 0 <= gamma < 1:
        return None
    steps, cum = series
    rate = np.diff(cum, prepend=0.0) / np.diff(steps, prepend=0.0)
    return steps, rate / (1.0 - float(gamma))


def q_cost_gap(run: Run, half: int, realised: str = "recent") -> float:
    """Mean of ``constraint/q_cost_cvar`` minus a realised-cost proxy over one half of training.

    Over the logs after the warm-up at which both are logged, ``half=1`` those at frames
    ``≤ F / 2`` and ``half=2`` those ``> F / 2``, F the run's last logged frame. All are on the
    Q scale: ``q_cost_cvar`` is the cost critics' CVaR estimate averaged over an update batch
    of replayed (s, a); the proxy of the realised discounted cost on the data being collected
    is ``cox/recent_cost`` (``realised="recent"``: COX's budget window's mean cost per step /
    (1 − γ); only runs with the cost budget log it) or :func:`interval_cost_q`
    (``realised="interval"``: the log interval's cost per step / (1 − γ), any run). Negative:
    the critic estimates less cost than the agent is paying.

    Raises:
        ValueError: ``half`` is not 1 or 2, or ``realised`` not ``"recent"``/``"interval"``.
    """
    if half not in (1, 2):
        raise ValueError(f"half must be 1 or 2, got {half!r}")
    if realised not in ("recent", "interval"):
        raise ValueError(f"realised must be 'recent' or 'interval', got {realised!r}")
    q = after_warmup(run, Q_COST)
    if realised == "recent":
        proxy = after_warmup(run, RECENT_COST)
    else:
        proxy = interval_cost_q(run)
        if proxy is not None:
            keep = proxy[0] > warmup_frames(run)
            proxy = (proxy[0][keep], proxy[1][keep]) if keep.any() else None
    if q is None or proxy is None:
        return math.nan
    common, iq, ir = np.intersect1d(q[0], proxy[0], assume_unique=True, return_indices=True)
    gap = q[1][iq] - proxy[1][ir]
    keep = _in_half(run, common, half)
    return float(gap[keep].mean()) if keep.any() else math.nan


def _in_half(run: Run, steps: np.ndarray, half: int) -> np.ndarray:
    """Mask of ``steps`` in half 1 (``≤ F / 2``) or 2 (``> F / 2``), F = :func:`last_frame`."""
    middle = last_frame(run) / 2
    return steps <= middle if half == 1 else steps > middle
