"""The learning-curve figures of ``coxq-plot`` (matplotlib, Agg canvas, never a display).

- ``eval_return.png``: ``eval/return`` against frames;
- ``eval_cost.png``: ``eval/cost`` against frames, with a dashed line at the limit D
  (``env.episode_cost_limit``);
- ``cumulative_cost.png``: ``train/cumulative_cost`` (Σ cost of every collected transition) with,
  dashed in the same colour, the group's budget line D × episodes (``train/budget_cumulative``).

The curve is the mean over a group's seeds on the steps all of them cover, the shaded band the
min–max over seeds or mean ± std (:func:`~coxq_torchrl.analysis.stats.aggregate`). A run
without a figure's metric is left out of that figure with a warning; a figure whose metric no
run has is an error. matplotlib is an optional extra (``pip install coxq-torchrl[plot]``).

With ``facet_key`` (``coxq-plot --facet-by``, by default the task key under ``--aggregate``),
each figure has one panel per value of that grouping key (one task each, on its own scale), the
groups that share the rest of their label share a colour in every panel, and one legend
serves them all: 21 (algorithm, task) curves on one axis, with ten colours, are unreadable.
A panel whose runs end at frames more than ``LOG_X_RATIO`` apart (an on-policy baseline given
ten times the frames) has a logarithmic frame axis, the rule of ``aggregate_curves.png``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from coxq_torchrl.analysis.grouping import Group, format_value, key_label
from coxq_torchrl.analysis.runs import BUDGET, Run, Series
from coxq_torchrl.analysis.stats import BANDS, Aggregate, aggregate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["CUMULATIVE_COST", "EVAL_COST", "EVAL_RETURN", "LOG_X_RATIO", "make_figures",
           "require_matplotlib"]

log = logging.getLogger(__name__)

EVAL_RETURN = "eval/return"
EVAL_COST = "eval/cost"
CUMULATIVE_COST = "train/cumulative_cost"
INSTALL_HINT = "coxq-plot needs matplotlib: pip install coxq-torchrl[plot]"
LOG_X_RATIO = 4.0  # longest / shortest last frame above which a panel's frame axis is log
FACET_COLUMNS = 3  # panels per row of a faceted figure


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


def _log_x(last_frames: Sequence[float]) -> bool:
    """Whether curves ending at these frames need a log frame axis (``LOG_X_RATIO`` apart)."""
    return (bool(last_frames) and min(last_frames) > 0
            and max(last_frames) >= LOG_X_RATIO * min(last_frames))


def _shown(steps, log_x: bool):
    """The points a frame axis can show: all, or on a log axis those after frame 0."""
    return steps > 0 if log_x else slice(None)


def _draw(ax, agg: Aggregate, color: str, label: str, log_x: bool = False) -> None:
    keep = _shown(agg.steps, log_x)
    marker = "o" if agg.steps.size <= 30 else None
    ax.plot(agg.steps[keep], agg.mean[keep], color=color, marker=marker, markersize=3.5,
            lw=1.6, label=f"{label} (n={agg.n})")
    ax.fill_between(agg.steps[keep], agg.lower[keep], agg.upper[keep], color=color, alpha=0.2,
                    lw=0)


class _Facets:
    """The panels of a faceted figure: group indices per value of ``key``, a colour per series.

    A series is the group's label without its ``key=value`` part, rebuilt from the group's
    ``label_keys`` (so a value containing ``", "`` cannot split it); a label not made of keys
    (``--name``) is kept whole. One algorithm thus keeps its colour in every task's panel.
    """

    def __init__(self, groups: Sequence[Group], key: str) -> None:
        missing = [g.label for g in groups if key not in g.values]
        if missing:
            keys = sorted({k for g in groups for k in g.values})
            raise ValueError(f"facet key {key!r} is not a grouping key of the groups "
                             f"{missing}; group by it too (--group-by ...,{key}) or facet by "
                             f"one of {keys}")
        self.key = key
        self.panels: dict[str, list[int]] = {}
        self.series: list[str] = []
        for i, g in enumerate(groups):
            value = format_value(g.values[key])
            self.panels.setdefault(value, []).append(i)
            self.series.append(self._series(g, key))
        names = list(dict.fromkeys(self.series))
        self.colors = dict(zip(names, _colors(len(names)), strict=True))

    @staticmethod
    def _series(group: Group, key: str) -> str:
        if key not in group.label_keys:
            return group.label
        return key_label(group.values, [k for k in group.label_keys if k != key]) or "runs"


def _faceted(facets: _Facets, title: str, ylabel: str, band: str, aggs: dict[int, Aggregate],
             extra: Callable[[Any, list[int], bool], None] | None = None):
    """One panel per facet value: the groups' curves, then ``extra(ax, indices, log_x)``."""
    Figure, FigureCanvasAgg = require_matplotlib()
    from matplotlib.lines import Line2D

    n = len(facets.panels)
    cols = min(FACET_COLUMNS, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.8 * cols, 3.6 * rows + 1.2), layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(f"{title}\nline: mean over seeds; shaded: {BANDS[band]}", fontsize=10)
    axes = list(fig.subplots(rows, cols, squeeze=False).flat)
    handles: dict[str, Any] = {}
    for ax, (value, indices) in zip(axes[:n], facets.panels.items(), strict=True):
        shown = [i for i in indices if i in aggs]
        log_x = _log_x([float(aggs[i].steps[-1]) for i in shown])
        counts = sorted({aggs[i].n for i in shown})
        n_text = (f" (n={counts[0]}" + (f"-{counts[-1]}" if len(counts) > 1 else "")
                  + " per line)") if counts else ""
        ax.set_title(f"{facets.key}={value}{n_text}", fontsize=9)
        ax.set_xlabel("frames" + (" (log scale)" if log_x else ""), fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if log_x:
            ax.set_xscale("log")
        for i in shown:
            name = facets.series[i]
            _draw(ax, aggs[i], facets.colors[name], name, log_x)
            # n can differ between panels: the panel's title gives it, the legend the name.
            handles.setdefault(name, ax.lines[-1])
        if extra is not None:
            extra(ax, indices, log_x)
        for line in ax.lines:
            label = line.get_label()
            if label.startswith("cost limit"):
                handles.setdefault(label, line)
            elif label.startswith("budget"):  # drawn in every colour: a neutral key
                handles.setdefault(label, Line2D([], [], color="black", ls="--", lw=1.2))
    for ax in axes[n:]:  # the grid's unused cells
        ax.set_visible(False)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncols=min(4, len(handles)), fontsize=8)
    return fig


def _limit_lines(ax, limits: Sequence[float]) -> None:
    for d in limits:
        ax.axhline(d, color="black", ls="--", lw=1.2, label=f"cost limit D = {d:g}")


def make_figures(groups: Sequence[Group], band: str = "minmax", *,
                 facet_key: str | None = None) -> dict[str, Figure]:
    """Build the three figures (not saved): file name -> matplotlib ``Figure``.

    ``eval_return.png``, ``eval_cost.png`` (a dashed ``axhline`` at each limit D of the runs,
    labelled ``cost limit D = …``) and ``cumulative_cost.png`` (per group the mean cumulative
    cost with its band and, dashed in the same colour, the mean budget D × episodes).

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`; each keeps its colour
            in every figure (with facets, each series does).
        band: ``"minmax"`` or ``"std"`` (see :func:`~coxq_torchrl.analysis.stats.aggregate`).
        facet_key: a grouping key (``"env.name"``): one panel per value, each with that
            value's groups and limits, one colour per series (the label without the facet
            key) and one legend below. ``None``, or a key all groups share: one axis.

    Raises:
        ValueError: no groups, a figure's metric (or the limit D) in no run, or a
            ``facet_key`` that is not a grouping key.
        ImportError: matplotlib is not installed (``pip install coxq-torchrl[plot]``).

    Examples:
        >>> from pathlib import Path
        >>> import numpy as np
        >>> from coxq_torchrl.analysis.grouping import group_runs
        >>> from coxq_torchrl.analysis.runs import Run
        >>> steps = np.array([100.0, 200.0])
        >>> metrics = {name: (steps, np.ones(2)) for name in ("eval/return", "eval/cost",
        ...            "train/cumulative_cost", "train/budget_cumulative")}
        >>> runs = [Run(Path(f"{a}{t}"), {"algo": {"name": a},
        ...             "env": {"name": t, "episode_cost_limit": 1.0}}, metrics)
        ...         for a in ("coxq", "orac") for t in ("A", "B")]
        >>> figs = make_figures(group_runs(runs, ["algo.name", "env.name"]),
        ...                     facet_key="env.name")
        >>> [ax.get_title() for ax in figs["eval_return.png"].axes]
        ['env.name=A (n=1 per line)', 'env.name=B (n=1 per line)']
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    if not groups:
        raise ValueError("no groups to plot")
    require_matplotlib()
    facets = _Facets(groups, facet_key) if facet_key is not None else None
    if facets is not None and len(facets.panels) < 2:
        facets = None
    colors = _colors(len(groups))
    figures: dict[str, Figure] = {}

    def limits_of(indices: Sequence[int]) -> list[float]:
        return sorted({d for i in indices for d in groups[i].episode_cost_limits})

    for fname, metric, title, ylabel in (
        ("eval_return.png", EVAL_RETURN, "Evaluation return", "eval return (mean of episodes)"),
        ("eval_cost.png", EVAL_COST, "Evaluation cost", "eval episodic cost (mean of episodes)"),
    ):
        aggs = _aggregate_groups(groups, _collect(groups, metric, fname), band, fname)
        if metric == EVAL_COST and not limits_of(range(len(groups))):
            raise ValueError("no run config has env.episode_cost_limit (the limit D of "
                             "eval_cost.png)")
        if facets is not None:
            extra = ((lambda ax, idx, _: _limit_lines(ax, limits_of(idx)))
                     if metric == EVAL_COST else None)
            figures[fname] = _faceted(facets, title, ylabel, band, aggs, extra)
            continue
        fig, ax = _new_axes(title, ylabel, band)
        for i, agg in aggs.items():
            _draw(ax, agg, colors[i], groups[i].label)
        if metric == EVAL_COST:
            _limit_lines(ax, limits_of(range(len(groups))))
        ax.legend(fontsize=8)
        figures[fname] = fig

    fname = "cumulative_cost.png"
    aggs = _aggregate_groups(groups, _collect(groups, CUMULATIVE_COST, fname), band, fname)
    budgets = _aggregate_groups(
        groups, _collect(groups, BUDGET, fname, getter=Run.budget_series), band, fname)
    title = "Cumulative collection cost vs. budget (dashed: D × episodes)"
    ylabel = "cumulative cost Σ c over collected transitions"
    if facets is not None:
        def budget_lines(ax, indices: list[int], log_x: bool) -> None:
            for i in indices:
                if i in budgets:
                    bud = budgets[i]
                    keep = _shown(bud.steps, log_x)
                    ax.plot(bud.steps[keep], bud.mean[keep], ls="--", lw=1.2,
                            color=facets.colors[facets.series[i]],
                            label="budget D × episodes (dashed, in each line's colour)")

        figures[fname] = _faceted(facets, title, ylabel, band, aggs, budget_lines)
        return figures
    fig, ax = _new_axes(title, ylabel, band)
    for i, agg in aggs.items():
        _draw(ax, agg, colors[i], groups[i].label)
    for i, bud in budgets.items():
        ax.plot(bud.steps, bud.mean, color=colors[i], ls="--", lw=1.2,
                label=f"{groups[i].label}: budget D × episodes")
    ax.legend(fontsize=8)
    figures[fname] = fig
    return figures
