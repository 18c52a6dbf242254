"""``claims.md``: the claims table (:mod:`~coxq_torchrl.analysis.claims`) as markdown.

One section per claim (a)-(f), each with the definitions of its quantities and a table with one
line per (quantity, group): ``n`` seeds, ``mean [low, high]`` (95 % Student-t), the IQM with
its 95 % stratified-bootstrap interval where computed, and the row's detail. Numbers have
three significant digits (frames: whole numbers); a missing value is ``–``.

``claims_summary.md`` (:func:`claims_summary_markdown`) is the same numbers as one table with
the groups side by side, the paired differences against the reference under their quantities.

Examples:
    >>> fmt(0.123456), fmt(17250.0), fmt(float("nan"))
    ('0.123', '17250', '–')
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coxq_torchrl.analysis.claims import CLAIMS

__all__ = ["SUMMARY_QUANTITIES", "claims_markdown", "claims_summary_markdown", "fmt",
           "write_claims_markdown", "write_claims_summary"]

HEADER = ("| quantity | group | D | n | mean [95 % t-interval] | IQM [95 % bootstrap] "
          "| detail |\n|---|---|---|---|---|---|---|")


def fmt(value: Any) -> str:
    """A number with three significant digits (a whole number from 1000 on); ``–`` for NaN."""
    if isinstance(value, str):
        return value
    if value is None or math.isnan(value):
        return "–"
    return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.3g}"


def _interval(point: float, low: float, high: float) -> str:
    if math.isnan(point):
        return "–"
    if math.isnan(low) or math.isnan(high):
        return fmt(point)
    return f"{fmt(point)} [{fmt(low)}, {fmt(high)}]"


def _escape(text: str) -> str:
    return str(text).replace("|", "\\|")


def claims_markdown(rows: Sequence[dict[str, Any]], *, title: str = "Claims") -> str:
    """The markdown of the claims table ``rows`` (from
    :func:`~coxq_torchrl.analysis.claims.claims_table`)."""
    lines = [f"## {title}", "",
             "Per group over seeds: mean with the 95 % Student-t interval; IQM with the 95 % "
             "stratified-bootstrap interval (rliable) where computed. Columns and definitions: "
             "`coxq_torchrl/analysis/claims.py`, docs/METRICS.md.", ""]
    for claim, text in CLAIMS.items():
        mine = [r for r in rows if claim in r["claim"].split(",")]
        if not mine:
            continue
        lines += [f"### ({claim}) {text}", ""]
        definitions = dict.fromkeys((r["quantity"], r["definition"]) for r in mine)
        lines += [f"- `{q}`: {_escape(d)}" for q, d in definitions] + ["", HEADER]
        for r in mine:
            lines.append("| " + " | ".join([
                f"`{r['quantity']}`", _escape(r["group"]), _escape(fmt(r["cost_limit"])),
                str(r["n"]), _interval(r["mean"], r["low"], r["high"]),
                _interval(r["iqm"], r["iqm_low"], r["iqm_high"]), _escape(r["detail"]),
            ]) + " |")
        lines.append("")
    return "\n".join(lines)


# The quantities of the side-by-side table, in its row order; a paired quantity's
# ``<name>_minus_<reference>`` row follows its own.
SUMMARY_QUANTITIES = (
    "train_cost_mean_over_D", "train_cost_mean_over_D_second_half", "train_cost_peak_over_D",
    "train_cost_within_D_frac", "train_cost_settle_frame", "cumulative_cost_over_budget",
    "q_cost_gap_interval_first_half", "final_eval_return", "final_eval_cost",
    "final_eval_cost_within_D_seeds", "cap_violated_frac_mean", "mgda_active_frac_mean",
)
_GREATER = re.compile(r"greater on (\d+ of \d+)")
_COUNT = re.compile(r"^(\d+/\d+)")


def _summary_cell(row: dict[str, Any]) -> str:
    detail = str(row["detail"])
    if row["quantity"].endswith("_within_D_seeds"):   # a fraction of seeds, no interval
        return detail.removesuffix(" seeds ≤ D") + " ≤ D" if detail else "–"
    cell = _interval(row["mean"], row["low"], row["high"])
    if row["quantity"] == "train_cost_settle_frame":  # the mean is over the seeds that settle
        count = _COUNT.match(detail)
        return f"{count.group(1)} ({cell})" if count else cell
    greater = _GREATER.search(detail)
    return f"{cell}, {greater.group(1)} > 0" if greater else cell


def claims_summary_markdown(rows: Sequence[dict[str, Any]], *,
                            reference: str | None = None) -> str:
    """One table, groups side by side: a cell per (quantity, group) of the claims ``rows``.

    Cells are the mean with its 95 % t-interval; a ``<quantity>_minus_<reference>`` row (the
    paired difference, this group minus ``reference`` seed by seed) adds on how many seeds it
    is > 0; ``train_cost_settle_frame`` shows the seeds that settle and their mean frame,
    ``final_eval_cost_within_D_seeds`` the seeds at or under D. The reference's column comes
    first. A group without a value shows ``–``.

    Examples:
        >>> rows = [{"quantity": "final_eval_return", "group": "coxq", "mean": 2.0,
        ...          "low": 1.0, "high": 3.0, "detail": ""}]
        >>> print(claims_summary_markdown(rows))
        | quantity | coxq |
        |---|---:|
        | `final_eval_return` | 2 [1, 3] |
    """
    groups = list(dict.fromkeys(r["group"] for r in rows))
    if reference is not None:
        first = [g for g in groups if g == reference or g.split("=")[-1] == reference]
        groups = first + [g for g in groups if g not in first]
    cells = {(r["quantity"], r["group"]): _summary_cell(r) for r in rows}
    names = []
    for name in SUMMARY_QUANTITIES:
        names.append(name)
        names += sorted({q for q, _ in cells if q.startswith(f"{name}_minus_")})
    lines = ["| quantity | " + " | ".join(_escape(g) for g in groups) + " |",
             "|---|" + "---:|" * len(groups)]
    for name in names:
        if not any((name, g) in cells for g in groups):
            continue
        lines.append(f"| `{name}` | "
                     + " | ".join(_escape(cells.get((name, g), "–")) for g in groups) + " |")
    return "\n".join(lines)


def write_claims_summary(rows: Sequence[dict[str, Any]], path: str | os.PathLike[str], *,
                         reference: str | None = None) -> Path:
    """Write :func:`claims_summary_markdown` of ``rows`` to ``path``; return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(claims_summary_markdown(rows, reference=reference) + "\n")
    return path


def write_claims_markdown(rows: Sequence[dict[str, Any]],
                          path: str | os.PathLike[str]) -> Path:
    """Write :func:`claims_markdown` of ``rows`` to ``path``; return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(claims_markdown(rows))
    return path
