"""Analysis of ``train_coxq.py`` runs: learning curves over seeds, summary tables, IQM.

The ``coxq-plot`` command (:mod:`coxq_torchrl.analysis.cli`) reads every run dir (a dir with
``.hydra/config.yaml`` and the trainer's tidy ``metrics.csv``) below the given paths
(:mod:`~coxq_torchrl.analysis.runs`), groups runs that differ only in their seed
(:mod:`~coxq_torchrl.analysis.grouping`), aligns the seeds' curves and computes intervals
(:mod:`~coxq_torchrl.analysis.stats`: Student-t with ``scipy.stats``, IQM and stratified
bootstrap with ``rliable``), and writes figures (:mod:`~coxq_torchrl.analysis.figures`; with
``--aggregate`` also the pooled curves of :mod:`~coxq_torchrl.analysis.aggregate_figures`) and
tables (:mod:`~coxq_torchrl.analysis.tables`); ``--claims`` adds the claims table
(:mod:`~coxq_torchrl.analysis.claims` from the per-run measures of
:mod:`~coxq_torchrl.analysis.run_measures`, markdown by
:mod:`~coxq_torchrl.analysis.claims_markdown`) and its figures
(:mod:`~coxq_torchrl.analysis.claims_figures`).

Examples:
    >>> import numpy as np
    >>> from coxq_torchrl.analysis import ci95_halfwidth, iqm
    >>> round(ci95_halfwidth([1.0, 2.0, 3.0]), 6), iqm(np.arange(8.0).reshape(4, 2))
    (2.484138, 3.5)
"""

from coxq_torchrl.analysis.aggregate_figures import make_aggregate_figures
from coxq_torchrl.analysis.claims import CLAIM_FIELDS, claims_table, write_claims
from coxq_torchrl.analysis.claims_figures import make_claims_figures
from coxq_torchrl.analysis.claims_markdown import (
    claims_markdown,
    claims_summary_markdown,
    write_claims_markdown,
    write_claims_summary,
)
from coxq_torchrl.analysis.cli import main, plot_groups
from coxq_torchrl.analysis.figures import make_figures
from coxq_torchrl.analysis.grouping import Group, group_runs, select_runs
from coxq_torchrl.analysis.runs import Run, find_runs, load_run, read_metrics
from coxq_torchrl.analysis.stats import (
    Aggregate,
    PooledCurve,
    aggregate,
    ci95_halfwidth,
    iqm,
    iqm_interval,
    pooled_curve,
    t_quantile_975,
)
from coxq_torchrl.analysis.tables import (
    aggregate_table,
    per_run,
    summarize,
    write_aggregate,
    write_runs,
    write_summary,
)

__all__ = [
    "CLAIM_FIELDS",
    "Aggregate",
    "Group",
    "PooledCurve",
    "Run",
    "aggregate",
    "aggregate_table",
    "ci95_halfwidth",
    "claims_markdown",
    "claims_summary_markdown",
    "claims_table",
    "find_runs",
    "group_runs",
    "iqm",
    "iqm_interval",
    "load_run",
    "main",
    "make_aggregate_figures",
    "make_claims_figures",
    "make_figures",
    "per_run",
    "plot_groups",
    "pooled_curve",
    "read_metrics",
    "select_runs",
    "summarize",
    "t_quantile_975",
    "write_aggregate",
    "write_claims",
    "write_claims_markdown",
    "write_claims_summary",
    "write_runs",
    "write_summary",
]
