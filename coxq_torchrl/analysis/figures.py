"""The learning-curve figures of ``coxq-plot`` (matplotlib, Agg canvas, never a display).

- ``eval_return.png``: ``eval/return`` against frames;
- ``eval_cost.png``: ``eval/cost`` against frames, with a dashed line at the limit D
  (``env.cost_limit``);
- ``cumulative_cost.png``: ``train/cumulative_cost`` (Σ cost of every collected transition) with,
  dashed in the same colour, the group's budget line D × episodes (``train/budget_cumulative``).

The curve is the mean over a group's seeds on the steps all of them cover, the shaded band the
min–max over seeds or mean ± std (:func:`~coxq_torchrl.analysis.stats.aggregate`). A run
without a figure's metric is left out of that figure with a warning; a figure whose metric no
run has is an error. matplotlib is an optional extra (``pip install coxq-torchrl[plot]``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from coxq_torchrl.analysis.grouping import Group
from coxq_torchrl.analysis.runs import BUDGET, Run, Series
from coxq_torchrl.analysis.stats import BANDS, Aggregate, aggregate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["EVAL_COST", "EVAL_RETURN", "CUMULATIVE_COST", "make_figures", "require_matplotlib"]

log = logging.getLogger(__name__)

EVAL_RETURN = "eval/return"
EVAL_COST = "eval/cost"
CUMULATIVE_COST = "train/cumulative_cost"
INSTALL_HINT = "coxq-plot needs matplotlib: pip install coxq-torchrl[plot]"


def require_matplotlib():
    """matplotlib's ``Figure`` and ``FigureCanvasAgg``; ImportError naming the extra if absent."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as err:
        raise ImportError(INSTALL_HINT) from err
    return Figure, FigureCanvasAgg


def _collect(groups: Sequence[Group], metric: str, needed_for: str,
             getter: Callable[[Run], Series | None] | None = None) -> dict[int, list[Series]]:
    """Per group index, the series of the runs that have ``metric``; warn about the others."""
    getter = getter or (lambda run: run.series(metric))
    per_group: dict[int, list[Series]] = {}
    missing = []
    for i, group in enumerate(groups):
        for run in group.runs:
            s = getter(run)
            if s is None:
                missing.append(run)
            else:
                per_group.setdefault(i, []).append(s)
    if not per_group:
        raise ValueError(
            f"no run has the metric {metric!r}, needed for {needed_for} "
            f"(runs: {', '.join(str(r.path) for g in groups for r in g.runs)})"
            + ("; were evaluations disabled (eval.every_frames=0)?" if metric.startswith("eval/")
               else "")
        )
    for run in missing:
        log.warning("%s: no %r; left out of %s", run.path, metric, needed_for)
    return per_group


def _aggregate_groups(groups: Sequence[Group], per_group: dict[int, list[Series]], band: str,
                      needed_for: str) -> dict[int, Aggregate]:
    out = {}
    for i, series in per_group.items():
        lengths = {float(s[0][-1]) for s in series}
        if len(lengths) > 1:
            log.warning("group %s: seeds end at different frames (%s); %s stops at the "
                        "shortest", groups[i].label, sorted(lengths), needed_for)
        try:
            out[i] = aggregate(series, band)
        except ValueError as err:
            log.warning("group %s: %s; left out of %s", groups[i].label, err, needed_for)
    return out


def _new_axes(title: str, ylabel: str, band: str):
    Figure, FigureCanvasAgg = require_matplotlib()
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    FigureCanvasAgg(fig)  # render with Agg; no pyplot, no display, no global state
    ax = fig.add_subplot()
    ax.set_title(f"{title}\nline: mean over seeds; shaded: {BANDS[band]}", fontsize=10)
    ax.set_xlabel("frames (collected transitions)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return fig, ax


def _colors(n: int) -> list[str]:
    import matplotlib

    cycle = matplotlib.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def _draw(ax, agg: Aggregate, color: str, label: str) -> None:
    marker = "o" if agg.steps.size <= 30 else None
    ax.plot(agg.steps, agg.mean, color=color, marker=marker, markersize=3.5, lw=1.6,
            label=f"{label} (n={agg.n})")
    ax.fill_between(agg.steps, agg.lower, agg.upper, color=color, alpha=0.2, lw=0)


def make_figures(groups: Sequence[Group], band: str = "minmax") -> dict[str, Figure]:
    """Build the three figures (not saved): file name -> matplotlib ``Figure``.

    ``eval_return.png``, ``eval_cost.png`` (a dashed ``axhline`` at each limit D of the runs,
    labelled ``cost limit D = …``) and ``cumulative_cost.png`` (per group the mean cumulative
    cost with its band and, dashed in the same colour, the mean budget D × episodes).

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`; each keeps its colour
            in every figure.
        band: ``"minmax"`` or ``"std"`` (see :func:`~coxq_torchrl.analysis.stats.aggregate`).

    Raises:
        ValueError: no groups, or a figure's metric (or the limit D) in no run.
        ImportError: matplotlib is not installed (``pip install coxq-torchrl[plot]``).
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    if not groups:
        raise ValueError("no groups to plot")
    require_matplotlib()
    colors = _colors(len(groups))
    figures: dict[str, Figure] = {}

    for fname, metric, title, ylabel in (
        ("eval_return.png", EVAL_RETURN, "Evaluation return", "eval return (mean of episodes)"),
        ("eval_cost.png", EVAL_COST, "Evaluation cost", "eval episodic cost (mean of episodes)"),
    ):
        aggs = _aggregate_groups(groups, _collect(groups, metric, fname), band, fname)
        fig, ax = _new_axes(title, ylabel, band)
        for i, agg in aggs.items():
            _draw(ax, agg, colors[i], groups[i].label)
        if metric == EVAL_COST:
            limits = sorted({d for g in groups for d in g.cost_limits})
            if not limits:
                raise ValueError("no run config has env.cost_limit (the limit D of "
                                 "eval_cost.png)")
            for d in limits:
                ax.axhline(d, color="black", ls="--", lw=1.2, label=f"cost limit D = {d:g}")
        ax.legend(fontsize=8)
        figures[fname] = fig

    fname = "cumulative_cost.png"
    aggs = _aggregate_groups(groups, _collect(groups, CUMULATIVE_COST, fname), band, fname)
    budgets = _aggregate_groups(
        groups, _collect(groups, BUDGET, fname, getter=Run.budget_series), band, fname)
    fig, ax = _new_axes("Cumulative collection cost vs. budget (dashed: D × episodes)",
                        "cumulative cost Σ c over collected transitions", band)
    for i, agg in aggs.items():
        _draw(ax, agg, colors[i], groups[i].label)
    for i, bud in budgets.items():
        ax.plot(bud.steps, bud.mean, color=colors[i], ls="--", lw=1.2,
                label=f"{groups[i].label}: budget D × episodes")
    ax.legend(fontsize=8)
    figures[fname] = fig
    return figures
