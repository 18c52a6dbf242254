"""The ``coxq-plot`` command: find, load, group and plot runs, and write their tables.

Usage::

    coxq-plot multirun/2026-12-13/10-00-00            # a sweep: every job dir below it
    coxq-plot outputs/ multirun/ --out plots/ --dpi 150
    coxq-plot multirun/... --group-by algo.name       # one curve per algorithm
    coxq-plot multirun/... --group-by algo.name,env.name --band std
    coxq-plot multirun/... --group-by ""              # every run in one group
    coxq-plot multirun/... --aggregate                # + aggregate.csv: IQM over tasks and seeds
    coxq-plot multirun/... --group-by algo.name,env.name --facet-by env.name  # a panel per task
    coxq-plot multirun/... --group-by algo.name --claims  # + the claims table and its figures
    coxq-plot multirun/... --name "replay.cost_priority=8.0=prioritised"  # a group's label
    coxq-plot multirun/... --where algo.name=coxq --where algo.name=orac  # only these runs

Written to ``--out`` (default ``./plots``): ``eval_return.png``, ``eval_cost.png``,
``cumulative_cost.png`` (:mod:`~coxq_torchrl.analysis.figures`), ``summary.csv``, ``runs.csv``
and, with ``--aggregate``, ``aggregate.csv`` (:mod:`~coxq_torchrl.analysis.tables`) and
``aggregate_curves.png`` (one line per method over its tasks,
:mod:`~coxq_torchrl.analysis.aggregate_figures`); with
``--claims``, also ``episode_cost.png``, ``diagnostics.png``
(:mod:`~coxq_torchrl.analysis.claims_figures`), ``claims.csv``, ``claims_runs.csv``
(:mod:`~coxq_torchrl.analysis.claims`), ``claims.md`` and ``claims_summary.md`` (the groups
side by side, :mod:`~coxq_torchrl.analysis.claims_markdown`).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from coxq_torchrl.analysis.aggregate_figures import make_aggregate_figures
from coxq_torchrl.analysis.claims import write_claims, write_claims_per_run
from coxq_torchrl.analysis.claims_figures import make_claims_figures
from coxq_torchrl.analysis.claims_markdown import write_claims_markdown, write_claims_summary
from coxq_torchrl.analysis.figures import make_figures, require_matplotlib
from coxq_torchrl.analysis.grouping import Group, group_runs, select_runs, split_condition
from coxq_torchrl.analysis.runs import find_runs, load_run
from coxq_torchrl.analysis.stats import BANDS
from coxq_torchrl.analysis.tables import write_aggregate, write_runs, write_summary

__all__ = ["main", "plot_groups"]

log = logging.getLogger("coxq_torchrl.analysis")


def plot_groups(groups: Sequence[Group], out_dir: str | os.PathLike[str], *,
                band: str = "minmax", dpi: int = 120, summary: bool = True,
                aggregate: dict | None = None, claims: dict | None = None,
                facet_key: str | None = None) -> list[Path]:
    """Write the figures of ``make_figures`` as PNGs, ``summary.csv`` and ``runs.csv``.

    Args:
        groups: from :func:`~coxq_torchrl.analysis.grouping.group_runs`.
        out_dir: created if needed; existing files of the same names are replaced.
        band: ``"minmax"`` or ``"std"``.
        dpi: resolution of the PNGs.
        summary: also write ``summary.csv`` and ``runs.csv``.
        aggregate: if given, also write ``aggregate.csv``, with these options of
            :func:`~coxq_torchrl.analysis.tables.aggregate_table` (``{}``: its defaults), and
            ``aggregate_curves.png``
            (:func:`~coxq_torchrl.analysis.aggregate_figures.make_aggregate_figures`, with
            the same ``method_key`` and ``task_key``).
        claims: if given, also write ``episode_cost.png``, ``diagnostics.png`` (when any run
            logs ``cox/*`` or the cost critic's estimate), ``claims.csv``, ``claims.md``,
            ``claims_summary.md`` and ``claims_runs.csv`` (the per-seed values), with these
            options of
            :func:`~coxq_torchrl.analysis.claims.claims_table`.
        facet_key: ``make_figures``' panels: one per value of this grouping key.

    Returns:
        the written files: ``eval_return.png``, ``eval_cost.png``, ``cumulative_cost.png``,
        then ``summary.csv``, ``runs.csv`` (and ``aggregate.csv``, ``aggregate_curves.png``;
        then the claims' PNGs,
        ``claims.csv``, ``claims.md``, ``claims_summary.md``, ``claims_runs.csv``).

    Raises:
        ValueError, ImportError: as ``make_figures``; ValueError as ``aggregate_table``.
    """
    figures = make_figures(groups, band=band, facet_key=facet_key)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for fname, fig in figures.items():
        path = out / fname
        fig.savefig(path, dpi=dpi)
        written.append(path)
    if summary:
        written.append(write_summary(groups, out / "summary.csv"))
        written.append(write_runs(groups, out / "runs.csv"))
    if aggregate is not None:
        written.append(write_aggregate(groups, out / "aggregate.csv", **aggregate))
        keys = {k: aggregate[k] for k in ("method_key", "task_key") if k in aggregate}
        for fname, fig in make_aggregate_figures(groups, **keys).items():
            fig.savefig(out / fname, dpi=dpi)
            written.append(out / fname)
    if claims is not None:
        for fname, fig in make_claims_figures(groups, band=band).items():
            fig.savefig(out / fname, dpi=dpi)
            written.append(out / fname)
        path, rows = write_claims(groups, out / "claims.csv", **claims)
        written += [path, write_claims_markdown(rows, out / "claims.md"),
                    write_claims_summary(rows, out / "claims_summary.md",
                                         reference=claims.get("reference")),
                    write_claims_per_run(groups, out / "claims_runs.csv", **claims)]
    return written


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="coxq-plot",
        description="Plot learning curves (mean over seeds with a band) and a summary table "
                    "from train_coxq.py run directories.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Figures: eval_return.png, eval_cost.png, cumulative_cost.png; tables: "
               "summary.csv (per group), runs.csv (per run), aggregate.csv and "
               "aggregate_curves.png (--aggregate: per method, IQM over tasks and seeds); "
               "--claims: claims.csv, claims.md, "
               "claims_summary.md, claims_runs.csv, episode_cost.png, diagnostics.png. Curves "
               "are means over seeds on the steps all seeds cover. A run dir holds "
               ".hydra/config.yaml and metrics.csv.")
    parser.add_argument("paths", nargs="+", metavar="RUN_DIR",
                        help="run dirs, or dirs below which to find them (multirun/, outputs/)")
    parser.add_argument("--out", default="plots", help="output dir (default: ./plots)")
    parser.add_argument(
        "--group-by", action="append", metavar="KEY[,KEY...]",
        help="dotted config keys defining a group (repeat or comma-separate; '' = one group). "
             "Default: every key except seed, checkpoint.*, logger.*, progress_bar, threads, "
             "device")
    parser.add_argument(
        "--where", action="append", default=[], metavar="KEY=VALUE",
        help="keep only the runs whose config has this value (as labels show it: true, 8.0, "
             "coxq); repeat a key for alternatives, give several keys for all of them")
    parser.add_argument("--band", choices=sorted(BANDS), default="minmax",
                        help="shaded band: min-max over seeds (default) or mean ± std")
    parser.add_argument("--dpi", type=int, default=120, help="PNG resolution (default: 120)")
    parser.add_argument("--aggregate", action="store_true",
                        help="also write aggregate.csv: per method, the IQM over tasks and "
                             "seeds with a 95%% stratified-bootstrap interval (rliable), and "
                             "aggregate_curves.png: per method, the IQM curves over tasks and "
                             "seeds of cost / D, cost / budget and normalised eval return")
    parser.add_argument("--method-key", default="algo.name",
                        help="config key naming a method in aggregate.csv (default: algo.name)")
    parser.add_argument("--task-key", default="env.name",
                        help="config key naming a task in aggregate.csv (default: env.name)")
    parser.add_argument("--facet-by", default=None, metavar="KEY",
                        help="eval_return.png, eval_cost.png and cumulative_cost.png get one "
                             "panel per value of this grouping key, one colour per remaining "
                             "label and one legend (default: with --aggregate the --task-key, "
                             "otherwise none; '' = one axis)")
    parser.add_argument("--reps", type=int, default=2000,
                        help="bootstrap resamples of aggregate.csv and of claims.csv's IQM "
                             "intervals (default: 2000; about a millisecond each per score and "
                             "method)")
    parser.add_argument("--bootstrap-seed", type=int, default=0,
                        help="seed of the bootstrap (default: 0)")
    parser.add_argument("--claims", action="store_true",
                        help="also write the claims table (claims.csv, claims.md, "
                             "claims_summary.md: per group, "
                             "collection cost vs D, spikes, final eval return and cost, budget, "
                             "COX diagnostics) and its figures episode_cost.png, diagnostics.png")
    parser.add_argument("--settle-window", type=int, default=5,
                        help="log intervals in the moving mean of episode cost whose settling "
                             "under D claims.csv reports (default: 5)")
    parser.add_argument("--final-evals", type=int, default=1,
                        help="claims.csv's final eval return and cost: the mean of the last "
                             "this many evals (default: 1, the last eval)")
    parser.add_argument("--reference", default="coxq",
                        help="claims.csv's paired differences (cost, peak, budget, return) are "
                             "each group's minus this group's, seed by seed (a label or a "
                             "grouping value; default: coxq)")
    parser.add_argument("--name", action="append", default=[], metavar="LABEL=NAME",
                        help="show the group labelled LABEL (as the default labels read, e.g. "
                             "'replay.cost_priority=8.0') as NAME in every table and figure; "
                             "repeat for several groups")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    args = parser.parse_args(argv)
    if args.dpi < 1:
        parser.error(f"--dpi must be >= 1, got {args.dpi}")
    if args.reps < 1:
        parser.error(f"--reps must be >= 1, got {args.reps}")
    for flag, value in (("--settle-window", args.settle_window),
                        ("--final-evals", args.final_evals)):
        if value < 1:
            parser.error(f"{flag} must be >= 1, got {value}")
    if args.bootstrap_seed < 0:
        parser.error(f"--bootstrap-seed must be >= 0, got {args.bootstrap_seed}")
    if args.group_by is not None:
        args.group_by = [k for item in args.group_by for k in item.split(",") if k.strip()]
    names = {}
    for item in args.name:
        label, sep, name = item.rpartition("=")
        if not sep or not label or not name.strip():
            parser.error(f"--name takes LABEL=NAME (a group's label, then its new name), "
                         f"got {item!r}")
        names[label] = name.strip()
    args.name = names
    for item in args.where:  # here before any run is read (select_runs splits them again)
        try:
            split_condition(item)
        except ValueError as err:
            parser.error(str(err))
    return args


def _facet_key(args: argparse.Namespace, groups: Sequence[Group]) -> str | None:
    """``--facet-by`` as given (``''``: none); unset, the task key under ``--aggregate`` when
    every group has it (an aggregate grouped by method alone keeps one axis)."""
    if args.facet_by is not None:
        return args.facet_by.strip() or None
    if args.aggregate and all(args.task_key in g.values for g in groups):
        return args.task_key
    return None


def rename_groups(groups: Sequence[Group], names: dict[str, str]) -> None:
    """Relabel groups in place, ``{old label: new name}``; a label no group has is an error."""
    labels = [g.label for g in groups]
    unknown = [label for label in names if label not in labels]
    if unknown:
        raise ValueError(f"--name: no group is labelled {unknown}; the labels are {labels}")
    for g in groups:
        if g.label in names:  # a chosen name is kept whole, never split into keys
            g.label, g.label_keys = names[g.label], ()
    new = [g.label for g in groups]
    if len(set(new)) != len(new):
        raise ValueError(f"--name gives two groups the same name: {new}")


def main(argv: list[str] | None = None) -> None:
    """The ``coxq-plot`` command: find, load, group and plot runs; print the written files."""
    args = _parse(argv)
    logging.basicConfig(level=logging.WARNING, format="coxq-plot: %(levelname)s: %(message)s")
    if args.verbose:
        log.setLevel(logging.INFO)
    aggregate = (dict(method_key=args.method_key, task_key=args.task_key, reps=args.reps,
                      seed=args.bootstrap_seed) if args.aggregate else None)
    claims = (dict(window=args.settle_window, final_evals=args.final_evals,
                   reference=args.reference, reps=args.reps, seed=args.bootstrap_seed)
              if args.claims else None)
    try:
        require_matplotlib()
        run_dirs = find_runs(args.paths)
        runs = []
        for run_dir in run_dirs:
            try:
                runs.append(load_run(run_dir))
            except ValueError as err:
                log.warning("skipping %s", err)
        if not runs:
            raise ValueError(f"none of the {len(run_dirs)} run dir(s) could be loaded")
        if args.where:
            runs = select_runs(runs, args.where)
        groups = group_runs(runs, args.group_by)
        rename_groups(groups, args.name)
        log.info("%d run(s) in %d group(s): %s", len(runs), len(groups),
                 "; ".join(f"{g.label} (n={len(g.runs)})" for g in groups))
        written = plot_groups(groups, args.out, band=args.band, dpi=args.dpi,
                              aggregate=aggregate, claims=claims,
                              facet_key=_facet_key(args, groups))
    except (ValueError, ImportError) as err:
        raise SystemExit(f"coxq-plot: error: {err}") from None
    # The command's result goes to stdout; diagnostics stay on the root logger (stderr).
    report = logging.getLogger("coxq_torchrl.analysis.report")
    report.propagate = False
    report.setLevel(logging.INFO)
    report.handlers = [logging.StreamHandler(sys.stdout)]
    report.info("coxq-plot: %d run(s), %d group(s); wrote:", len(runs), len(groups))
    for path in written:
        report.info("  %s", path)
