"""The tables of ``coxq-plot``: ``summary.csv`` (per group), ``runs.csv`` (per run) and, with
``--aggregate``, ``aggregate.csv`` (per method, IQM over tasks and seeds).

``summary.csv`` takes each seed's *last logged* value (not interpolated) and the population std
(``ddof=0``); its confidence intervals use the sample std (``ddof=1``):
``mean ± t_{0.975, n-1} · s / √n`` (:func:`~coxq_torchrl.analysis.stats.ci95_halfwidth`).
Floats are written in full precision, a missing value as ``nan``.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coxq_torchrl.analysis import run_measures as rm
from coxq_torchrl.analysis.figures import CUMULATIVE_COST, EVAL_COST, EVAL_RETURN
from coxq_torchrl.analysis.grouping import Group, format_value
from coxq_torchrl.analysis.runs import Run, Series
from coxq_torchrl.analysis.stats import ci95_halfwidth, iqm_interval

__all__ = [
    "AGGREGATE_FIELDS", "RUN_FIELDS", "SUMMARY_FIELDS", "aggregate_table", "per_run",
    "summarize", "task_return_ranges", "write_aggregate", "write_runs", "write_summary",
]

log = logging.getLogger(__name__)

EVAL_LENGTH = "eval/episode_length"
TIMERS = ("time/collect_s", "time/update_s", "time/eval_s")  # cumulative seconds per phase

SUMMARY_FIELDS = (
    "group", "n_seeds", "seeds", "cost_limit", "final_frames",
    "final_eval_return_mean", "final_eval_return_std", "final_eval_return_ci95",
    "final_eval_cost_mean", "final_eval_cost_std", "final_eval_cost_ci95",
    "final_cumulative_cost_mean", "final_cumulative_cost_std", "final_cumulative_cost_ci95",
    "final_budget_cumulative_mean", "peak_train_episode_cost_mean", "loop_time_s_mean", "runs",
)
RUN_FIELDS = (
    "group", "seed", "final_frames", "final_eval_return", "final_eval_cost",
    "final_eval_episode_length", "final_cumulative_cost", "final_budget_cumulative",
    "peak_train_episode_cost", "loop_time_s", "run",
)
# scale-free scores that can be pooled over tasks (see aggregate_table)
AGGREGATE_SCORES = ("eval_return_norm", "eval_cost_over_limit", "cost_over_budget",
                    "train_cost_over_limit")
_MISSING = object()
AGGREGATE_FIELDS = ("method", "n_tasks", "n_runs", "tasks", "final_frames", *(
    f"{s}_{part}" for s in AGGREGATE_SCORES for part in ("iqm", "low", "high")))


def _peak_episode_cost(run: Run) -> Series | None:
    """``train/episode_cost`` logged after the warm-up frames, as a one-point series of its max."""
    series = rm.after_warmup(run, rm.EPISODE_COST)
    if series is None:
        return None
    steps, values = series
    return steps[-1:], values.max(keepdims=True)


def _loop_time(run: Run) -> Series | None:
    """Seconds the training loop spent collecting, updating and evaluating (``time/*_s``)."""
    timers = [run.series(name) for name in TIMERS]
    if any(t is None for t in timers):
        return None
    return timers[0][0][-1:], np.asarray([sum(float(t[1][-1]) for t in timers)])


def _final(run: Run, getter: Callable[[Run], Series | None]) -> float:
    series = getter(run)
    return math.nan if series is None else float(series[1][-1])


def _getter(metric: str) -> Callable[[Run], Series | None]:
    return lambda run: run.series(metric)


def _finals(group: Group, getter: Callable[[Run], Series | None]) -> np.ndarray:
    """Each run's last logged value, over the runs that have the series."""
    return np.asarray([v for v in (_final(r, getter) for r in group.runs) if not math.isnan(v)])


def _mean(arr: np.ndarray) -> float:
    return float(arr.mean()) if arr.size else math.nan


def _std(arr: np.ndarray) -> float:
    return float(arr.std()) if arr.size else math.nan


def _last_frame(runs: Sequence[Run]) -> int | float:
    steps = [s[0][-1] for r in runs for m in (EVAL_RETURN, EVAL_COST, CUMULATIVE_COST)
             if (s := r.series(m)) is not None]
    return int(max(steps)) if steps else math.nan


def _run_name(run: Run) -> str:
    """The sweep folder and job of a run (e.g. ``toy/3``): published tables hold no machine path."""
    return "/".join(run.path.parts[-2:])


def summarize(groups: Sequence[Group]) -> list[dict[str, Any]]:
    """One row per group with the columns of ``summary.csv`` (``SUMMARY_FIELDS``).

    ``final_*`` take each run's last logged value (not interpolated) of ``eval/return``,
    ``eval/cost``, ``train/cumulative_cost`` and the budget; means and population stds
    (``ddof=0``) are over the runs that logged the metric (NaN when none did). ``*_ci95`` is
    the half-width of the 95 % Student-t interval for the mean (sample std, ``ddof=1``; NaN
    with one run). ``peak_train_episode_cost_mean`` is the mean over runs of each run's largest
    ``train/episode_cost`` logged after ``collector.warmup_frames``; ``loop_time_s_mean`` the
    mean of each run's ``time/collect_s + time/update_s + time/eval_s`` (the training loop's
    seconds, without start-up). ``final_frames`` is the largest last step of the group's runs
    (over those metrics).
    """
    rows = []
    for group in groups:
        ret = _finals(group, _getter(EVAL_RETURN))
        cost = _finals(group, _getter(EVAL_COST))
        cum = _finals(group, _getter(CUMULATIVE_COST))
        limits = group.episode_cost_limits
        rows.append({
            "group": group.label,
            "n_seeds": len(group.runs),
            "seeds": " ".join(format_value(s) for s in group.seeds),
            "cost_limit": (limits[0] if len(limits) == 1
                           else " ".join(f"{d:g}" for d in limits) or math.nan),
            "final_frames": _last_frame(group.runs),
            "final_eval_return_mean": _mean(ret),
            "final_eval_return_std": _std(ret),
            "final_eval_return_ci95": ci95_halfwidth(ret),
            "final_eval_cost_mean": _mean(cost),
            "final_eval_cost_std": _std(cost),
            "final_eval_cost_ci95": ci95_halfwidth(cost),
            "final_cumulative_cost_mean": _mean(cum),
            "final_cumulative_cost_std": _std(cum),
            "final_cumulative_cost_ci95": ci95_halfwidth(cum),
            "final_budget_cumulative_mean": _mean(_finals(group, Run.budget_series)),
            "peak_train_episode_cost_mean": _mean(_finals(group, _peak_episode_cost)),
            "loop_time_s_mean": _mean(_finals(group, _loop_time)),
            "runs": ";".join(_run_name(r) for r in group.runs),
        })
    return rows


def per_run(groups: Sequence[Group]) -> list[dict[str, Any]]:
    """One row per run with the columns of ``runs.csv`` (``RUN_FIELDS``): the per-seed values
    behind :func:`summarize` (NaN where a run did not log the metric)."""
    return [{
        "group": group.label,
        "seed": format_value(run.seed),
        "final_frames": _last_frame([run]),
        "final_eval_return": _final(run, _getter(EVAL_RETURN)),
        "final_eval_cost": _final(run, _getter(EVAL_COST)),
        "final_eval_episode_length": _final(run, _getter(EVAL_LENGTH)),
        "final_cumulative_cost": _final(run, _getter(CUMULATIVE_COST)),
        "final_budget_cumulative": _final(run, Run.budget_series),
        "peak_train_episode_cost": _final(run, _peak_episode_cost),
        "loop_time_s": _final(run, _loop_time),
        "run": _run_name(run),
    } for group in groups for run in group.runs]


# ---------------------------------------------------------------------------- aggregate (IQM)
def _scores(run: Run) -> dict[str, float]:
    budget = _final(run, Run.budget_series)
    limit = run.episode_cost_limit
    return {
        "eval_return": _final(run, _getter(EVAL_RETURN)),
        "eval_cost_over_limit": (_final(run, _getter(EVAL_COST)) / limit
                                 if limit else math.nan),
        "cost_over_budget": (_final(run, _getter(CUMULATIVE_COST)) / budget
                             if budget else math.nan),
        "train_cost_over_limit": rm.train_cost_over_limit(run),
    }


def task_return_ranges(runs: Sequence[Run],
                       task_key: str = "env.name") -> dict[str, tuple[float, float]]:
    """Per task (``task_key``'s value, formatted), the lowest and highest final eval return of
    its runs: the scale of ``aggregate.csv``'s ``eval_return_norm`` and of the pooled return
    curves. Runs without an ``eval/return`` are skipped.

    Examples:
        >>> from pathlib import Path
        >>> runs = [Run(Path(str(r)), {"env": {"name": "T"}},
        ...             {"eval/return": (np.array([1.0, 2.0]), np.array([0.0, r]))})
        ...         for r in (3.0, 7.0)]
        >>> task_return_ranges(runs)
        {'T': (3.0, 7.0)}
    """
    finals: dict[str, list[float]] = {}
    for run in runs:
        value = _final(run, _getter(EVAL_RETURN))
        if not math.isnan(value):
            finals.setdefault(format_value(run.get(task_key)), []).append(value)
    return {task: (min(values), max(values)) for task, values in finals.items()}


def aggregate_table(groups: Sequence[Group], *, method_key: str = "algo.name",
                    task_key: str = "env.name", reps: int = 2000,
                    seed: int = 0) -> list[dict[str, Any]]:
    """One row per method (``AGGREGATE_FIELDS``): IQM and 95 % stratified-bootstrap interval
    over its tasks and seeds (:func:`~coxq_torchrl.analysis.stats.iqm_interval`).

    Each run gives four scale-free scores, so that tasks can be pooled:
    ``eval_return_norm`` (its final eval return, min-max normalised per task over every run of
    that task in ``groups``: 0 the task's worst run, 1 its best, 1 when all are equal),
    ``eval_cost_over_limit`` (final eval cost / D), ``cost_over_budget`` (final cumulative
    collection cost / the budget D × episodes) and ``train_cost_over_limit`` (the mean
    collection cost per training episode after the warm-up / D,
    :func:`~coxq_torchrl.analysis.run_measures.train_cost_over_limit`). A method's runs form a
    (seeds × tasks) matrix, runs of a task in seed order; every task of a method needs the same
    number of runs. ``final_frames`` is the largest last step of the method's runs, so that a
    method given a larger budget (an on-policy baseline, say) shows in the pooled table.

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`.
        method_key: the config key naming the method (rows).
        task_key: the config key naming the task (the bootstrap's strata).
        reps, seed: of the bootstrap.

    Raises:
        ValueError: a run lacks a key or a score, or a method's tasks differ in their number
            of runs.
    """
    cells: dict[Any, dict[Any, list[Run]]] = {}
    for run in (r for g in groups for r in g.runs):
        method, task = run.get(method_key, _MISSING), run.get(task_key, _MISSING)
        for key, value in ((method_key, method), (task_key, task)):
            if value is _MISSING:
                raise ValueError(f"{run.path}: no {key!r} in its config (aggregate.csv "
                                 f"needs a method and a task per run)")
        cells.setdefault(format_value(method), {}).setdefault(format_value(task), []).append(run)
    frame = pd.DataFrame([
        {"method": m, "task": t, "run": r, **_scores(r)}
        for m, tasks in cells.items() for t, runs in tasks.items() for r in runs])
    bad = frame[frame[["eval_return", *AGGREGATE_SCORES[1:]]].isna().any(axis=1)]
    if len(bad):
        raise ValueError("aggregate.csv needs each run's final eval/return, eval/cost, a "
                         "nonzero cost limit D and budget, and train/episode_cost after the "
                         "warm-up; missing in "
                         + ", ".join(_run_name(r) for r in bad["run"]))
    ranges = task_return_ranges(list(frame["run"]), task_key)
    low = frame["task"].map(lambda t: ranges[t][0])
    span = frame["task"].map(lambda t: ranges[t][1]) - low
    frame["eval_return_norm"] = ((frame["eval_return"] - low) / span.where(span > 0)).fillna(1.0)
    rows = []
    for method, part in frame.groupby("method", sort=False):
        counts = part.groupby("task", sort=False).size()
        if counts.nunique() != 1:
            raise ValueError(f"method {method!r}: its tasks have different numbers of runs "
                             f"({counts.to_dict()}); the stratified bootstrap needs a "
                             "(seeds × tasks) matrix")
        row: dict[str, Any] = {"method": method, "n_tasks": len(counts), "n_runs": len(part),
                               "tasks": " ".join(map(str, counts.index)),
                               "final_frames": _last_frame(list(part["run"]))}
        for score in AGGREGATE_SCORES:
            matrix = np.stack([g[score].to_numpy() for _, g in part.groupby("task", sort=False)],
                              axis=1)
            point, lo, hi = iqm_interval(matrix, reps=reps, seed=seed)
            row.update({f"{score}_iqm": point, f"{score}_low": lo, f"{score}_high": hi})
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------- writing
def _write_csv(rows: list[dict], fields: Sequence[str], path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # object dtype: ints stay ints next to NaN, floats keep repr precision
    pd.DataFrame(rows, columns=list(fields), dtype=object).to_csv(path, index=False,
                                                                  na_rep="nan")
    return path


def write_summary(groups: Sequence[Group], path: str | os.PathLike[str]) -> Path:
    """Write :func:`summarize` as CSV (floats in full precision) and return its path."""
    return _write_csv(summarize(groups), SUMMARY_FIELDS, path)


def write_runs(groups: Sequence[Group], path: str | os.PathLike[str]) -> Path:
    """Write :func:`per_run` as CSV (floats in full precision) and return its path."""
    return _write_csv(per_run(groups), RUN_FIELDS, path)


def write_aggregate(groups: Sequence[Group], path: str | os.PathLike[str],
                    **kwargs: Any) -> Path:
    """Write :func:`aggregate_table` (``kwargs`` are its options) as CSV; return its path."""
    return _write_csv(aggregate_table(groups, **kwargs), AGGREGATE_FIELDS, path)
