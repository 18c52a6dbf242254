"""The pooled learning curves of ``coxq-plot --aggregate``: one line per method over all its tasks.

``aggregate_curves.png`` has four panels, each on a scale that tasks share, so that a method's
runs on every task can be pooled as ``aggregate.csv`` pools their final values:

- collection cost per training episode / D (``train/episode_cost`` after the warm-up, as
  :func:`~coxq_torchrl.analysis.run_measures.train_cost_over_limit` reads it), dashed at 1;
  the full range, and the same zoomed to 0 to ``ZOOM`` × D, where early spikes leave the scale;
- cumulative collection cost / the budget line D × episodes (``train/cumulative_cost`` over
  :meth:`~coxq_torchrl.analysis.runs.Run.budget_series`, at the steps where the budget is
  positive), dashed at 1;
- eval return, min-max normalised per task with the task's final eval returns over every run
  in the figure (:func:`~coxq_torchrl.analysis.tables.task_return_ranges`, the scale of
  ``aggregate.csv``'s ``eval_return_norm``: 0 the task's worst final return, 1 its best), so a
  curve can leave [0, 1] before the end; a task whose final returns are all equal has no scale
  and its runs are left out of this panel (``aggregate.csv`` scores them 1).

Each line is the IQM over the method's runs (tasks × seeds) at each step, the band their
interquartile range (:func:`~coxq_torchrl.analysis.stats.pooled_curve`). When the methods'
runs end at frames more than ``LOG_X_RATIO`` apart (an on-policy baseline given ten times the
frames, say), the frame axis is logarithmic so that the shorter runs stay readable.

The per-group figures of :mod:`~coxq_torchrl.analysis.figures` draw one line per
(method, task) group instead, in one panel per task under ``--aggregate``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from coxq_torchrl.analysis import run_measures as rm
from coxq_torchrl.analysis.figures import (
    CUMULATIVE_COST,
    EVAL_RETURN,
    LOG_X_RATIO,
    _colors,
    _log_x,
    _shown,
    require_matplotlib,
)
from coxq_torchrl.analysis.grouping import Group, format_value
from coxq_torchrl.analysis.runs import Run, Series
from coxq_torchrl.analysis.stats import PooledCurve, pooled_curve
from coxq_torchrl.analysis.tables import task_return_ranges

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["AGGREGATE_FIGURE", "LOG_X_RATIO", "ZOOM", "make_aggregate_figures",
           "pooled_series"]

log = logging.getLogger(__name__)

AGGREGATE_FIGURE = "aggregate_curves.png"
ZOOM = 3.0  # the zoomed cost panel shows 0 to ZOOM × D


def _episode_cost_over_limit(run: Run) -> Series | None:
    series = rm.after_warmup(run, rm.EPISODE_COST)
    if series is None or not run.episode_cost_limit:
        return None
    return series[0], series[1] / run.episode_cost_limit


def _cost_over_budget(run: Run) -> Series | None:
    cost, budget = run.series(CUMULATIVE_COST), run.budget_series()
    if cost is None or budget is None:
        return None
    steps, values = cost
    line = np.interp(steps, budget[0], budget[1], left=0.0)
    keep = line > 0
    if not keep.any():
        return None
    return steps[keep], values[keep] / line[keep]


def _return_normaliser(runs: Sequence[Run],
                       task_key: str) -> Callable[[Run], Series | None]:
    ranges = task_return_ranges(runs, task_key)

    def normalised(run: Run) -> Series | None:
        series = run.series(EVAL_RETURN)
        task = ranges.get(format_value(run.get(task_key)))
        if series is None or task is None:
            return None
        low, high = task
        if high == low:  # every final return of the task equal: no scale to normalise with
            return None
        return series[0], (series[1] - low) / (high - low)

    return normalised


# (panel title, y label, dashed reference line at 1 or None, per-run getter or "return",
# upper y limit or None)
PANELS: tuple[tuple[str, str, str | None, Any, float | None], ...] = (
    ("Collection cost per training episode / D", "train/episode_cost / D (after warm-up)",
     "D", _episode_cost_over_limit, None),
    (f"The same, zoomed to 0-{ZOOM:g} × D", "train/episode_cost / D (after warm-up)",
     "D", _episode_cost_over_limit, ZOOM),
    ("Cumulative collection cost / budget line", "Σ c / (D × episodes)", "budget line",
     _cost_over_budget, None),
    ("Eval return, min-max normalised per task", "(return − task's worst final) / its range",
     None, "return", None),
)


def pooled_series(groups: Sequence[Group], getter: Callable[[Run], Series | None], *,
                  method_key: str = "algo.name",
                  needed_for: str = AGGREGATE_FIGURE) -> dict[str, list[Series]]:
    """Per method (``method_key``'s value, in order of appearance), its runs' series.

    Runs for which ``getter`` returns ``None`` are left out with a warning naming the run and
    ``needed_for``.

    Raises:
        ValueError: a run has no ``method_key`` in its config.
    """
    out: dict[str, list[Series]] = {}
    for run in (r for g in groups for r in g.runs):
        method = run.get(method_key)
        if method is None:
            raise ValueError(f"{run.path}: no {method_key!r} in its config ({AGGREGATE_FIGURE} "
                             f"pools runs by method)")
        series = getter(run)
        if series is None:
            log.warning("%s: left out of %s (a metric, D or the budget is missing)",
                        run.path, needed_for)
            continue
        out.setdefault(format_value(method), []).append(series)
    return out


def make_aggregate_figures(groups: Sequence[Group], *, method_key: str = "algo.name",
                           task_key: str = "env.name") -> dict[str, Figure]:
    """Build ``aggregate_curves.png`` (not saved): ``{file name: matplotlib Figure}``.

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`, typically grouped by
            method and task; the runs are pooled by ``method_key`` whatever the grouping.
        method_key: the config key naming a method (one line per value).
        task_key: the config key naming a task (the strata of the return normalisation).

    Raises:
        ValueError: no groups, a run without ``method_key``, or a panel no run has data for.
        ImportError: matplotlib is not installed (``pip install coxq-torchrl[plot]``).

    Examples:
        >>> from pathlib import Path
        >>> cfg = {"algo": {"name": "coxq"}, "env": {"name": "T", "episode_cost_limit": 2.0}}
        >>> steps = np.array([100.0, 200.0])
        >>> run = Run(Path("r"), cfg, {"train/episode_cost": (steps, np.array([4.0, 1.0])),
        ...     "train/cumulative_cost": (steps, np.array([4.0, 5.0])),
        ...     "train/budget_cumulative": (steps, np.array([2.0, 4.0])),
        ...     "eval/return": (steps, np.array([0.0, 3.0]))})
        >>> other = Run(Path("s"), cfg, {**run.metrics, "eval/return": (steps, np.ones(2))})
        >>> from coxq_torchrl.analysis.grouping import group_runs
        >>> list(make_aggregate_figures(group_runs([run, other], ["env.name"])))
        ['aggregate_curves.png']
    """
    if not groups:
        raise ValueError("no groups to plot")
    Figure, FigureCanvasAgg = require_matplotlib()
    runs = [r for g in groups for r in g.runs]
    normalised = _return_normaliser(runs, task_key)
    panels = []
    pooled: dict[Any, dict[str, PooledCurve]] = {}  # the two cost panels share their curves
    for title, ylabel, reference, getter, top in PANELS:
        if getter not in pooled:
            where = f"the panel {title!r} of {AGGREGATE_FIGURE}"
            per_method = pooled_series(groups, normalised if getter == "return" else getter,
                                       method_key=method_key, needed_for=where)
            if not per_method:
                raise ValueError(f"{AGGREGATE_FIGURE}: no run has the data of the panel "
                                 f"{title!r}")
            pooled[getter] = {}
            for method, series in per_method.items():
                try:
                    pooled[getter][method] = pooled_curve(series)
                except ValueError as err:
                    log.warning("method %s: %s; left out of %s", method, err, where)
        panels.append((title, ylabel, reference, top, pooled[getter]))
    methods = list(dict.fromkeys(format_value(r.get(method_key)) for r in runs))
    colors = dict(zip(methods, _colors(len(methods)), strict=True))
    tasks = {m: len({format_value(r.get(task_key)) for r in runs
                     if format_value(r.get(method_key)) == m}) for m in methods}
    log_x = _log_x([float(c.steps[-1]) for *_, curves in panels for c in curves.values()])

    fig = Figure(figsize=(14, 9), layout="constrained")
    FigureCanvasAgg(fig)  # render with Agg; no pyplot, no display, no global state
    fig.suptitle("Pooled over tasks and seeds; line: IQM over runs; shaded: interquartile range",
                 fontsize=10)
    for ax, (title, ylabel, reference, top, curves) in zip(fig.subplots(2, 2).flat, panels,
                                                           strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("frames (collected transitions)"
                      + (", log scale: the methods' runs differ in length" if log_x else ""),
                      fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
        if log_x:
            ax.set_xscale("log")
        for method, curve in curves.items():
            n_tasks = tasks[method]
            keep = _shown(curve.steps, log_x)
            ax.plot(curve.steps[keep], curve.iqm[keep], color=colors[method], lw=1.6,
                    label=f"{method} ({n_tasks} task{'s' if n_tasks > 1 else ''}, "
                          f"n={curve.n})")
            ax.fill_between(curve.steps[keep], curve.q25[keep], curve.q75[keep],
                            color=colors[method], alpha=0.18, lw=0)
        if reference is not None:
            ax.axhline(1.0, color="black", ls="--", lw=1.2, label=reference)
        if top is not None:
            ax.set_ylim(-0.05 * top, top)
        ax.legend(fontsize=7)
    return {AGGREGATE_FIGURE: fig}
