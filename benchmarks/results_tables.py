"""Markdown tables for docs/RESULTS.md from the summary.csv and runs.csv that coxq-plot writes.

    python benchmarks/results_tables.py docs/results/hopper_ablation [--per-run] [--digits 1]

Prints a table per group (mean ± population std over seeds, and the 95 % Student-t interval
for the mean as ``[low, high]``), with ``--per-run`` one row per run, and, where the dir holds
the ``aggregate.csv`` of ``coxq-plot --aggregate``, one row per method (IQM over tasks and seeds
with its 95 % stratified-bootstrap interval). Nothing is computed here beyond mean ± half-width
and the ratio of the mean collection cost to the mean budget; the statistics are coxq-plot's.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path


def _f(value: str, digits: int) -> str:
    x = float(value)
    return "n/a" if math.isnan(x) else f"{x:.{digits}f}"


def _stat(row: dict, name: str, digits: int) -> str:
    mean, std, hw = (float(row[f"{name}_{s}"]) for s in ("mean", "std", "ci95"))
    text = f"{mean:.{digits}f} ± {std:.{digits}f}"
    if not math.isnan(hw):
        text += f" [{mean - hw:.{digits}f}, {mean + hw:.{digits}f}]"
    return text


def _algo(label: str) -> str:
    return label.removeprefix("algo.name=")


def _iqm(row: dict, name: str, digits: int) -> str:
    point, low, high = (float(row[f"{name}_{s}"]) for s in ("iqm", "low", "high"))
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _aggregate_table(rows: list[dict], digits: int) -> None:
    print()
    print("| algo | tasks | runs | frames | eval return (normalised per task) | eval cost / D "
          "| collection cost / budget | episode cost after warm-up / D |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['method']} | {r['tasks']} | {r['n_runs']} | {r['final_frames']} "
              f"| {_iqm(r, 'eval_return_norm', 3)} | {_iqm(r, 'eval_cost_over_limit', digits + 1)} "
              f"| {_iqm(r, 'cost_over_budget', 3)} | {_iqm(r, 'train_cost_over_limit', 3)} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="a coxq-plot --out dir")
    parser.add_argument("--digits", type=int, default=1)
    parser.add_argument("--per-run", action="store_true", help="also the per-run table")
    args = parser.parse_args()
    d = args.digits
    with (args.dir / "summary.csv").open() as fh:
        groups = list(csv.DictReader(fh))
    with (args.dir / "runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))

    print("| algo | seeds | frames | eval return | eval cost | collection cost | budget D × "
          "episodes | cost / budget | peak train episode cost | loop time (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for g in groups:
        ratio = float(g["final_cumulative_cost_mean"]) / float(g["final_budget_cumulative_mean"])
        print(f"| {_algo(g['group'])} | {g['seeds']} | {g['final_frames']} "
              f"| {_stat(g, 'final_eval_return', d)} | {_stat(g, 'final_eval_cost', d)} "
              f"| {_stat(g, 'final_cumulative_cost', d)} "
              f"| {_f(g['final_budget_cumulative_mean'], d)} | {ratio:.3f} "
              f"| {_f(g['peak_train_episode_cost_mean'], d)} "
              f"| {_f(g['loop_time_s_mean'], 0)} |")
    aggregate = args.dir / "aggregate.csv"
    if aggregate.is_file():
        with aggregate.open() as fh:
            _aggregate_table(list(csv.DictReader(fh)), d)
    if not args.per_run:
        return
    print()
    print("| algo | seed | eval return | eval cost | eval episode length | collection cost "
          "| budget | peak train episode cost | loop time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {_algo(r['group'])} | {r['seed']} | {_f(r['final_eval_return'], d)} "
              f"| {_f(r['final_eval_cost'], d)} | {_f(r['final_eval_episode_length'], 0)} "
              f"| {_f(r['final_cumulative_cost'], d)} "
              f"| {_f(r['final_budget_cumulative'], d)} "
              f"| {_f(r['peak_train_episode_cost'], d)} | {_f(r['loop_time_s'], 0)} |")


if __name__ == "__main__":
    main()
