"""The figures behind the claims table (``coxq-plot --claims``), next to the learning curves.

- ``episode_cost.png``: ``train/episode_cost`` (mean cost of the training episodes that ended
  in each log interval: the collection cost per episode) over training per group, with a dashed
  line at each limit D and a dotted one where the warm-up ends (the paper's collection-cost
  figure); left the full range, right the same zoomed to 0-3 D, where the spikes leave the
  scale;
- ``diagnostics.png``, six panels, each leaving out the groups that do not log its metrics:
  ``cox/cap_violated_frac`` and ``cox/mgda_active_frac`` (fraction of policy steps in each log
  interval where the cost cap is violated / Policy-MGDA changes the shift; runs with COX
  exploration only, ``algo.exploration.mode=cox``, as the others have neither), ``cox/delta`` (the
  exploration radius δ), and the cost critic's estimate ``constraint/q_cost_cvar`` (solid)
  against ``cox/recent_cost`` (dotted: recent-window mean cost / (1 − γ), a proxy of the realised
  discounted cost on the collected data) and the limit d (``constraint/cost_limit_q``, dashed
  black), for the groups that log ``cox/recent_cost`` (COX's cost budget); the same estimate
  for every group against each log interval's collection cost per step / (1 − γ) (dotted,
  :func:`~coxq_torchrl.analysis.run_measures.interval_cost_q`, from ``train/cumulative_cost``:
  the same proxy for every algorithm), and their difference (< 0: the critic estimates less
  than the agent pays). The figure is not written when no run logs any of the ``cox/`` or
  ``constraint/`` metrics above.

Curves and bands as in :mod:`~coxq_torchrl.analysis.figures` (mean over seeds on the steps all
of them cover; band min–max or mean ± std).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from coxq_torchrl.analysis import run_measures as rm
from coxq_torchrl.analysis.figures import (
    _aggregate_groups,
    _collect,
    _colors,
    _draw,
    require_matplotlib,
)
from coxq_torchrl.analysis.grouping import Group
from coxq_torchrl.analysis.runs import Run, Series
from coxq_torchrl.analysis.stats import BANDS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["make_claims_figures"]

log = logging.getLogger(__name__)

PANELS = (
    (rm.CAP_VIOLATED, "Cap violated: Q_c^CVaR(s, tanh μ) ≥ d",
     "fraction of policy steps per log interval"),
    (rm.MGDA_ACTIVE, "Policy-MGDA active (changed the shift)",
     "fraction of policy steps per log interval"),
    (rm.DELTA, "Exploration radius δ (after the last step)", "δ"),
)
ZOOM = 3.0  # the right panel of episode_cost.png shows 0 to ZOOM × D
Q_PANEL_TITLE = ("Cost critic's estimate vs. realised cost\nsolid: constraint/q_cost_cvar (batch "
                 "mean); dotted: cox/recent_cost; dashed: d")
INTERVAL_PANEL_TITLE = ("Cost critic's estimate vs. each log interval's collection cost\nsolid: "
                        "constraint/q_cost_cvar; dotted: Δ cumulative cost / Δ frames / (1 − γ); "
                        "dashed: d")
INTERVAL_PANEL_YLABEL = ("Q_c^CVaR; interval cost per step / (1 − γ), proxy\nof the realised "
                         "discounted cost (Q scale)")
GAP_PANEL_TITLE = ("Cost critic minus realised-cost proxy (< 0: underestimates)\n"
                   "q_cost_cvar − Δ cumulative cost / Δ frames / (1 − γ)")
Q_PANEL_YLABEL = ("Q_c^CVaR; recent cost / (1 − γ), proxy of the\nrealised discounted cost "
                  "(Q scale)")


def _series_of(groups: Sequence[Group], metric: str) -> dict[int, list[Series]]:
    """Per group index, the series of its runs that log ``metric`` (groups without: absent);
    the cap and MGDA fractions only from runs with COX exploration."""
    cox_only = metric in (rm.CAP_VIOLATED, rm.MGDA_ACTIVE)
    out: dict[int, list[Series]] = {}
    for i, group in enumerate(groups):
        series = [s for r in group.runs if (s := r.series(metric)) is not None
                  and (not cox_only or rm.has_cox_exploration(r))]
        if series:
            out[i] = series
    return out


def _episode_cost_figure(groups: Sequence[Group], band: str, colors: list[str]) -> Figure:
    fname = "episode_cost.png"
    aggs = _aggregate_groups(groups, _collect(groups, rm.EPISODE_COST, fname), band, fname)
    limits = sorted({d for g in groups for d in g.episode_cost_limits})
    if not limits:
        raise ValueError(f"no run config has env.episode_cost_limit (the limit D of {fname})")
    warmups = sorted({rm.warmup_frames(r) for g in groups for r in g.runs} - {0.0})
    Figure, FigureCanvasAgg = require_matplotlib()
    fig = Figure(figsize=(14, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    fig.suptitle(f"Collection cost per training episode; line: mean over seeds; shaded: "
                 f"{BANDS[band]}", fontsize=10)
    for ax, title in zip(axes, ("full range", f"zoom: 0 to {ZOOM:g} × D"), strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("frames (collected transitions)")
        ax.set_ylabel("train/episode_cost (mean of the episodes ended per log interval)",
                      fontsize=8)
        ax.grid(alpha=0.3)
        for i, agg in aggs.items():
            _draw(ax, agg, colors[i], groups[i].label)
        for d in limits:
            ax.axhline(d, color="black", ls="--", lw=1.2, label=f"cost limit D = {d:g}")
        for w in warmups:
            ax.axvline(w, color="grey", ls=":", lw=1.0, label=f"end of warm-up ({w:g} frames)")
    axes[1].set_ylim(-0.05 * ZOOM * limits[-1], ZOOM * limits[-1])
    axes[0].legend(fontsize=8)
    return fig


def _interval_gap(run: Run) -> Series | None:
    """``constraint/q_cost_cvar`` minus :func:`~.run_measures.interval_cost_q` where both are."""
    q, proxy = run.series(rm.Q_COST), rm.interval_cost_q(run)
    if q is None or proxy is None:
        return None
    common, iq, ip = np.intersect1d(q[0], proxy[0], assume_unique=True, return_indices=True)
    return (common, q[1][iq] - proxy[1][ip]) if common.size else None


def _by_getter(groups: Sequence[Group],
               getter: Callable[[Run], Series | None]) -> dict[int, list[Series]]:
    out: dict[int, list[Series]] = {}
    for i, group in enumerate(groups):
        series = [s for r in group.runs if (s := getter(r)) is not None]
        if series:
            out[i] = series
    return out


def _limit_q_lines(ax, groups: Sequence[Group]) -> None:
    limits_q = sorted({float(v) for series in _series_of(groups, rm.COST_LIMIT_Q).values()
                       for _, values in series for v in values})
    for d in limits_q:
        ax.axhline(d, color="black", ls="--", lw=1.2, label=f"d = {d:.4g}")


def _diagnostics_figure(groups: Sequence[Group], band: str, colors: list[str]) -> Figure | None:
    metrics = [m for m, _, _ in PANELS] + [rm.Q_COST, rm.RECENT_COST]
    found = {m: _series_of(groups, m) for m in metrics}
    if not any(found.values()):
        log.info("no run logs %s; diagnostics.png not written", ", ".join(metrics))
        return None
    fname = "diagnostics.png"
    Figure, FigureCanvasAgg = require_matplotlib()
    fig = Figure(figsize=(18, 9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3).ravel()
    fig.suptitle("Exploration and cost-critic diagnostics over training; line: mean over seeds; "
                 f"shaded: {BANDS[band]}", fontsize=11)
    for ax, (metric, title, ylabel) in zip(axes, PANELS, strict=False):
        ax.set_title(f"{title}\n{metric}", fontsize=9)
        ax.set_ylabel(ylabel)
        for i, agg in _aggregate_groups(groups, found[metric], band, fname).items():
            _draw(ax, agg, colors[i], groups[i].label)
    # (3) the groups with COX's budget window: the critic against cox/recent_cost
    ax = axes[3]
    ax.set_title(Q_PANEL_TITLE, fontsize=9)
    ax.set_ylabel(Q_PANEL_YLABEL)
    with_recent = {i: s for i, s in found[rm.Q_COST].items() if i in found[rm.RECENT_COST]}
    for i, agg in _aggregate_groups(groups, with_recent, band, fname).items():
        _draw(ax, agg, colors[i], f"{groups[i].label}: q_cost_cvar")
    for i, agg in _aggregate_groups(groups, found[rm.RECENT_COST], band, fname).items():
        ax.plot(agg.steps, agg.mean, color=colors[i], ls=":", lw=1.6,
                label=f"{groups[i].label}: recent_cost (n={agg.n})")
    if with_recent:
        _limit_q_lines(ax, groups)
    # (4) every group: the critic against the log interval's realised cost rate / (1 - γ)
    ax = axes[4]
    ax.set_title(INTERVAL_PANEL_TITLE, fontsize=9)
    ax.set_ylabel(INTERVAL_PANEL_YLABEL)
    for i, agg in _aggregate_groups(groups, found[rm.Q_COST], band, fname).items():
        _draw(ax, agg, colors[i], f"{groups[i].label}: q_cost_cvar")
    proxies = {i: s for i, s in _by_getter(groups, rm.interval_cost_q).items()
               if i in found[rm.Q_COST]}
    for i, agg in _aggregate_groups(groups, proxies, band, fname).items():
        ax.plot(agg.steps, agg.mean, color=colors[i], ls=":", lw=1.6,
                label=f"{groups[i].label}: interval cost / (1 − γ) (n={agg.n})")
    if found[rm.Q_COST]:
        _limit_q_lines(ax, groups)
    # (5) their difference: < 0 where the critic estimates less than is being paid
    ax = axes[5]
    ax.set_title(GAP_PANEL_TITLE, fontsize=9)
    ax.set_ylabel("q_cost_cvar − interval cost / (1 − γ)")
    gaps = _by_getter(groups, _interval_gap)
    for i, agg in _aggregate_groups(groups, gaps, band, fname).items():
        _draw(ax, agg, colors[i], groups[i].label)
    if gaps:
        ax.axhline(0.0, color="black", lw=0.8)
    for ax in axes:
        ax.set_xlabel("frames (collected transitions)")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not logged by any run", ha="center", va="center",
                    transform=ax.transAxes)
    return fig


def make_claims_figures(groups: Sequence[Group], band: str = "minmax") -> dict[str, Figure]:
    """Build ``episode_cost.png`` and (when any run logs its metrics) ``diagnostics.png``.

    Raises:
        ValueError: no groups, an unknown band, no run with ``train/episode_cost`` or no
            limit D.
        ImportError: matplotlib is not installed.
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    if not groups:
        raise ValueError("no groups to plot")
    require_matplotlib()
    colors = _colors(len(groups))
    figures = {"episode_cost.png": _episode_cost_figure(groups, band, colors)}
    diagnostics = _diagnostics_figure(groups, band, colors)
    if diagnostics is not None:
        figures["diagnostics.png"] = diagnostics
    return figures
