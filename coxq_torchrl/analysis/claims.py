"""The claims table of ``coxq-plot --claims``: ``claims.csv``, one row per (quantity, group).

Each run gives one number per quantity (:mod:`~coxq_torchrl.analysis.run_measures`); a row
aggregates a group's seeds. Columns (``CLAIM_FIELDS``):

- ``claim``: the claim the row bears on, (a)-(f) below; ``quantity``: its name;
  ``group``: the group's label; ``cost_limit``: D (the group's runs' ``env.episode_cost_limit``);
- ``n``: the seeds with a value; ``mean``, ``ci95``, ``low``, ``high``: their mean and the
  95 % Student-t interval ``mean ± ci95`` (:func:`~coxq_torchrl.analysis.stats.ci95_halfwidth`;
  NaN with one seed);
- ``iqm``, ``iqm_low``, ``iqm_high``: the interquartile mean over the seeds and its 95 %
  stratified-bootstrap interval (rliable, :func:`~coxq_torchrl.analysis.stats.iqm_interval`),
  for the quantities marked IQM below (NaN for the others);
- ``detail``: counts (seeds at or under D, seeds that never settle, paired seeds);
- ``definition``: what the row measured, in words (the text below, with the options filled in).

Quantities ("after the warm-up": logs at frames > ``collector.warmup_frames``; statistics of a
logged curve are over its log intervals, unweighted):

(a) collection cost per episode against D (and (b) for the mean):
  ``train_cost_mean_over_D`` (IQM, paired) mean ``train/episode_cost`` after the warm-up / D;
  ``train_cost_mean_over_D_second_half`` (IQM, paired) the same over the logs at frames
  ``> F/2``, F the run's last logged frame (late training, after the early overshoot);
  ``train_cost_within_D_frac`` fraction of those log intervals with episode cost ≤ D;
  ``train_cost_settle_frame`` the first frame from which the trailing moving mean of
  ``window`` logged episode costs stays ≤ D up to the end; mean over the seeds that settle,
  ``detail`` counts those that never do.
(b) spikes: ``train_cost_peak_over_D`` (IQM, paired) the largest logged episode cost after
  the warm-up / D (a log interval's mean over its episodes, the curve's peak).
(c) return: ``final_eval_return`` (IQM, paired) the mean of the last ``final_evals``
  ``eval/return`` values.
(d) eval cost: ``final_eval_cost`` (IQM) the same over ``eval/cost``;
  ``final_eval_cost_within_D_seeds``: the fraction of seeds whose final eval cost is ≤ D
  (no interval).
(e) budget: ``cumulative_cost_over_budget`` (IQM, paired) the last ``train/cumulative_cost`` /
  the last ``train/budget_cumulative`` (D × episodes).
(f) diagnostics: ``cap_violated_frac_mean``, ``mgda_active_frac_mean`` the mean of
  ``cox/cap_violated_frac``, ``cox/mgda_active_frac`` after the warm-up, over the runs with
  COX exploration (``algo.exploration.mode=cox``: the others have no cap and no MGDA);
  ``q_cost_gap_first_half``, ``q_cost_gap_second_half`` the mean of
  ``constraint/q_cost_cvar − cox/recent_cost`` over the logs at frames ≤ F/2 and > F/2 (F the
  run's last logged frame); ``cox/recent_cost`` (recent mean cost / (1 − γ)) is a proxy of the
  realised discounted cost on the collected data, so a negative gap means the cost critic
  estimates less than the agent pays; ``q_cost_gap_interval_first_half``, ``..._second_half``
  the same with the log interval's collection cost per step / (1 − γ) (from
  ``train/cumulative_cost``, :func:`~coxq_torchrl.analysis.run_measures.interval_cost_q`) in
  place of ``cox/recent_cost``: a proxy every algorithm has.

Each quantity marked *paired* also gets ``<quantity>_minus_<reference>`` rows: per seed, the
group's value minus the reference group's on the same seed, over the seeds both have (one row
per group but the reference; ``detail`` lists the seeds and on how many the difference is
> 0).

A row is written only where at least one seed of the group has the quantity (groups that do
not log ``cox/*`` have no (f) rows). ``claims_runs.csv`` (:func:`claims_per_run`) holds the
per-seed values behind the rows: one line per run, one column per quantity (NaN: not logged,
or for ``train_cost_settle_frame`` never settled).

Examples:
    >>> from pathlib import Path
    >>> from coxq_torchrl.analysis.grouping import Group
    >>> from coxq_torchrl.analysis.runs import Run
    >>> runs = [Run(Path(f"r{s}"), {"seed": s, "env": {"episode_cost_limit": 1.0}},
    ...             {"eval/cost": (np.array([5.0]), np.array([c]))})
    ...         for s, c in ((0, 0.5), (1, 2.0))]
    >>> rows = claims_table([Group("coxq", {}, runs)], reps=10)
    >>> [(r["quantity"], r["mean"], r["detail"]) for r in rows]
    [('final_eval_cost', 1.25, ''), ('final_eval_cost_within_D_seeds', 0.5, '1/2 seeds ≤ D')]
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coxq_torchrl.analysis import run_measures as rm
from coxq_torchrl.analysis.grouping import Group, format_value
from coxq_torchrl.analysis.runs import Run
from coxq_torchrl.analysis.stats import ci95_halfwidth, iqm_interval

__all__ = ["CLAIMS", "CLAIM_FIELDS", "claims_per_run", "claims_table", "write_claims",
           "write_claims_per_run"]

log = logging.getLogger(__name__)

CLAIMS = {
    "a": "COX-Q's collection cost per episode tracks D",
    "b": "ORAC's spikes: peak and mean collection cost per episode over D",
    "c": "TQC-Lag vs COX-Q: final eval return",
    "d": "eval cost ≤ D at the end",
    "e": "cumulative collection cost against the budget line",
    "f": "why: cap violations, MGDA, cost-critic estimate against realised cost",
}
CLAIM_FIELDS = ("claim", "quantity", "group", "cost_limit", "n", "mean", "ci95", "low", "high",
                "iqm", "iqm_low", "iqm_high", "detail", "definition")


@dataclass(frozen=True)
class _Quantity:
    claim: str
    name: str
    definition: str
    measure: Callable[[Run], float]
    iqm: bool = False
    kind: str = "mean"  # "mean", "settle" (NaN = never), "seed_fraction" (of an indicator)
    paired: bool = False  # also a per-seed difference against the reference group


def _quantities(window: int, final_evals: int) -> list[_Quantity]:
    last = ("the last eval" if final_evals == 1 else f"the mean of the last {final_evals} evals")
    after = "after the warm-up (frames > collector.warmup_frames)"
    return [
        _Quantity("a,b", "train_cost_mean_over_D",
                  f"mean over log intervals of train/episode_cost {after}, divided by D",
                  rm.train_cost_over_limit, iqm=True, paired=True),
        _Quantity("a", "train_cost_mean_over_D_second_half",
                  f"mean over log intervals of train/episode_cost {after} at frames > F/2, F "
                  "the run's last logged frame, divided by D",
                  lambda run: rm.train_cost_over_limit(run, half=2), iqm=True, paired=True),
        _Quantity("a", "train_cost_within_D_frac",
                  f"fraction of log intervals {after} with train/episode_cost <= D",
                  rm.train_cost_within_limit_frac),
        _Quantity("a", "train_cost_settle_frame",
                  f"first frame from which the trailing moving mean of {window} logged "
                  f"train/episode_cost values {after} stays <= D to the end; mean over the "
                  "seeds that settle",
                  lambda run: rm.settle_frame(run, window), kind="settle"),
        _Quantity("b", "train_cost_peak_over_D",
                  f"largest logged train/episode_cost {after} (a log interval's mean over its "
                  "episodes), divided by D",
                  lambda run: rm.train_cost_over_limit(run, "max"), iqm=True, paired=True),
        _Quantity("c", "final_eval_return", f"eval/return at {last}",
                  lambda run: rm.final_value(run, "eval/return", final_evals), iqm=True,
                  paired=True),
        _Quantity("d", "final_eval_cost", f"eval/cost at {last}",
                  lambda run: rm.final_value(run, "eval/cost", final_evals), iqm=True),
        _Quantity("d", "final_eval_cost_within_D_seeds",
                  f"fraction of seeds whose eval/cost at {last} is <= D",
                  lambda run: _at_most_limit(rm.final_value(run, "eval/cost", final_evals),
                                             run),
                  kind="seed_fraction"),
        _Quantity("e", "cumulative_cost_over_budget",
                  "last train/cumulative_cost / last train/budget_cumulative (D x episodes)",
                  rm.cost_over_budget, iqm=True, paired=True),
        _Quantity("f", "cap_violated_frac_mean",
                  f"mean over log intervals of cox/cap_violated_frac {after}; runs with "
                  "COX exploration only (algo.exploration.mode=cox)",
                  lambda run: rm.cox_mean_after_warmup(run, rm.CAP_VIOLATED)),
        _Quantity("f", "mgda_active_frac_mean",
                  f"mean over log intervals of cox/mgda_active_frac {after}; runs with "
                  "COX exploration only (algo.exploration.mode=cox)",
                  lambda run: rm.cox_mean_after_warmup(run, rm.MGDA_ACTIVE)),
        *(_Quantity("f", f"q_cost_gap_{name}_half",
                    "mean of constraint/q_cost_cvar - cox/recent_cost (recent mean cost / "
                    "(1 - gamma), a proxy of the realised discounted cost on the collected "
                    f"data) over the logs {after} at frames {side} F/2, F the run's last "
                    "logged frame; < 0: the cost critic estimates less than is paid",
                    lambda run, half=half: rm.q_cost_gap(run, half))
          for half, name, side in ((1, "first", "<="), (2, "second", ">"))),
        *(_Quantity("f", f"q_cost_gap_interval_{name}_half",
                    "mean of constraint/q_cost_cvar - (the log interval's collection cost per "
                    "step, from train/cumulative_cost) / (1 - gamma), the same proxy for every "
                    f"algorithm, over the logs {after} at frames {side} F/2",
                    lambda run, half=half: rm.q_cost_gap(run, half, "interval"))
          for half, name, side in ((1, "first", "<="), (2, "second", ">"))),
    ]


def _at_most_limit(value: float, run: Run) -> float:
    limit = run.episode_cost_limit
    if math.isnan(value) or limit is None:
        return math.nan
    return float(value <= limit)


def _episode_cost_limit(group: Group) -> float | str:
    limits = group.episode_cost_limits
    return limits[0] if len(limits) == 1 else " ".join(f"{d:g}" for d in limits) or math.nan


def _row(quantity: _Quantity, name: str, definition: str, group: Group, values: np.ndarray,
         detail: str, reps: int, seed: int, with_iqm: bool) -> dict[str, Any]:
    finite = values[np.isfinite(values)]
    mean = float(finite.mean()) if finite.size else math.nan
    half = ci95_halfwidth(finite)
    iqm = low = high = math.nan
    if with_iqm and finite.size:
        iqm, low, high = iqm_interval(finite[:, None], reps=reps, seed=seed)
    return {"claim": quantity.claim, "quantity": name, "group": group.label,
            "cost_limit": _episode_cost_limit(group), "n": int(finite.size), "mean": mean,
            "ci95": half, "low": mean - half, "high": mean + half, "iqm": iqm, "iqm_low": low,
            "iqm_high": high, "detail": detail, "definition": definition}


def _seed_list(runs: Sequence[Run]) -> str:
    return " ".join(format_value(r.seed) for r in runs)


def _find_reference(groups: Sequence[Group], reference: str) -> Group | None:
    # A group's full label (a --name too) is exact; a grouping value may be shared.
    matches = [g for g in groups if g.label == reference] or [
        g for g in groups if reference in map(format_value, g.values.values())]
    if len(matches) > 1:
        raise ValueError(f"reference {reference!r} matches several groups: "
                         f"{[g.label for g in matches]}; give a full group label")
    return matches[0] if matches else None


def _paired(group: Group, ref: Group, measure: Callable[[Run], float]) -> tuple[np.ndarray, str]:
    mine = {format_value(r.seed): measure(r) for r in group.runs}
    theirs = {format_value(r.seed): measure(r) for r in ref.runs}
    seeds = [s for s in mine if s in theirs
             and np.isfinite(mine[s]) and np.isfinite(theirs[s])]
    diffs = np.asarray([mine[s] - theirs[s] for s in seeds], dtype=np.float64)
    if not seeds:
        return diffs, "no common seed"
    return diffs, (f"paired seeds: {' '.join(seeds)}; greater on {int((diffs > 0).sum())} "
                   f"of {len(seeds)}")


def claims_table(groups: Sequence[Group], *, window: int = 5, final_evals: int = 1,
                 reference: str | None = "coxq", reps: int = 2000,
                 seed: int = 0) -> list[dict[str, Any]]:
    """The rows of ``claims.csv`` (``CLAIM_FIELDS``), claim by claim, group by group.

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`.
        window: log intervals in the moving mean of ``train_cost_settle_frame``.
        final_evals: evals averaged in ``final_eval_*`` (the last ``final_evals``).
        reference: the group the paired differences are taken against, by label
            (``"algo.name=coxq"``) or by a grouping value (``"coxq"``); ``None``, or a
            reference that no group matches (a warning), leaves those rows out.
        reps, seed: of the IQM's bootstrap.

    Raises:
        ValueError: no groups, a bad ``window``/``final_evals``, or a reference that matches
            several groups.
    """
    if not groups:
        raise ValueError("no groups for the claims table")
    for name, value in (("window", window), ("final_evals", final_evals)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    ref = _find_reference(groups, reference) if reference is not None else None
    if reference is not None and ref is None:
        log.warning("claims: no group matches the reference %r (groups: %s); no paired "
                    "differences", reference, [g.label for g in groups])
    rows = []
    for quantity in _quantities(window, final_evals):
        for group in groups:
            values = np.asarray([quantity.measure(r) for r in group.runs], dtype=np.float64)
            detail = ""
            if quantity.kind == "settle":
                # "never" is a seed with episode costs whose moving mean ends above D
                logged = [(r, v) for r, v in zip(group.runs, values, strict=True)
                          if rm.after_warmup(r, rm.EPISODE_COST) is not None]
                if not logged:
                    continue
                never = [r for r, v in logged if np.isnan(v)]
                detail = (f"{len(logged) - len(never)}/{len(logged)} seeds settle"
                          + (f"; never: seeds {_seed_list(never)}" if never else ""))
            elif not np.isfinite(values).any():
                continue
            row = _row(quantity, quantity.name, quantity.definition, group, values, detail,
                       reps, seed, quantity.iqm)
            if quantity.kind == "seed_fraction":
                row.update(ci95=math.nan, low=math.nan, high=math.nan,
                           detail=f"{int(np.nansum(values))}/{row['n']} seeds ≤ D")
            rows.append(row)
        if quantity.paired and ref is not None:
            name = f"{quantity.name}_minus_{reference}"
            for group in groups:
                if group is ref:
                    continue
                diffs, detail = _paired(group, ref, quantity.measure)
                if not diffs.size:
                    continue
                rows.append(_row(quantity, name, f"per seed, {quantity.definition}, of this "
                                 f"group minus that of {ref.label} (same seed)", group, diffs,
                                 detail, reps, seed, with_iqm=False))
    return rows


def claims_per_run(groups: Sequence[Group], *, window: int = 5,
                   final_evals: int = 1) -> list[dict[str, Any]]:
    """One row per run: ``group``, ``seed``, ``run`` (its sweep folder and job) and the value of
    every per-run quantity of :func:`claims_table` (not the paired difference)."""
    quantities = _quantities(window, final_evals)
    return [{"group": group.label, "seed": format_value(run.seed),
             "run": "/".join(run.path.parts[-2:]),
             **{q.name: q.measure(run) for q in quantities}}
            for group in groups for run in group.runs]


def write_claims_per_run(groups: Sequence[Group], path: str | os.PathLike[str], *,
                         window: int = 5, final_evals: int = 1, **_: Any) -> Path:
    """Write :func:`claims_per_run` as CSV (``claims_table``'s other options are ignored)."""
    rows = claims_per_run(groups, window=window, final_evals=final_evals)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(path, index=False, na_rep="nan")
    return path


def write_claims(groups: Sequence[Group], path: str | os.PathLike[str],
                 **kwargs: Any) -> tuple[Path, list[dict[str, Any]]]:
    """Write :func:`claims_table` (``kwargs`` are its options) as CSV; return the path and rows."""
    rows = claims_table(groups, **kwargs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows, columns=list(CLAIM_FIELDS), dtype=object).to_csv(path, index=False,
                                                                        na_rep="nan")
    return path, rows
