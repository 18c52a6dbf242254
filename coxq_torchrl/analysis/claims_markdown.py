"""``claims.md``: the claims table (:mod:`~coxq_torchrl.analysis.claims`) as markdown.

One section per claim (a)-(f), each with the definitions of its quantities and a table with one
line per (quantity, group): ``n`` seeds, ``mean [low, high]`` (95 % Student-t), the IQM with
its 95 % stratified-bootstrap interval where computed, and the row's detail. Numbers have
three significant digits (frames: whole numbers); a missing value is ``–``.

Examples:
    >>> fmt(0.123456), fmt(17250.0), fmt(float("nan"))
    ('0.123', '17250', '–')
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coxq_torchrl.analysis.claims import CLAIMS

__all__ = ["claims_markdown", "fmt", "write_claims_markdown"]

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


def write_claims_markdown(rows: Sequence[dict[str, Any]],
                          path: str | os.PathLike[str]) -> Path:
    """Write :func:`claims_markdown` of ``rows`` to ``path``; return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(claims_markdown(rows))
    return path
