"""The run's tidy metrics file ``<run dir>/metrics.csv``: one ``frames,metric,value`` row each.

The trainer appends every logged value here, whatever ``logger.backend`` is (csv, tensorboard,
wandb or none), and ``coxq-plot`` (:mod:`coxq_torchrl.analysis`) reads it back with one
``pandas.read_csv``. The long ("tidy") form is what an appending writer can keep valid: the set
of metrics changes between rows (eval rows, losses that start after the warm-up), which a wide
table with one column per metric could only follow by rewriting its header. A metric with no
value in an interval (NaN) has no row, as in the CSV logger's files. On resume the file is cut
back to the checkpoint's frame (:meth:`MetricsFile.truncate`), so the rows that the resumed run
logs again appear once. docs/METRICS.md describes the format.
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["COLUMNS", "FILE_NAME", "MetricsFile"]

log = logging.getLogger(__name__)

FILE_NAME = "metrics.csv"
COLUMNS = ("frames", "metric", "value")


class MetricsFile:
    """Append-only writer of a run's ``metrics.csv`` (``frames,metric,value``).

    Each :meth:`append` opens, writes and closes the file, so a run that is killed leaves every
    row logged before it on disk. Values are written with ``repr`` (full float precision); NaN
    values are skipped (no row).

    Args:
        path: the file, usually ``<run dir>/metrics.csv``; its folder is created on first write.

    Examples:
        >>> import tempfile
        >>> f = MetricsFile(Path(tempfile.mkdtemp()) / "metrics.csv")
        >>> f.append(20, {"train/cumulative_cost": 1.5, "train/episode_cost": float("nan")})
        >>> f.append(40, {"train/cumulative_cost": 3.0})
        >>> print(f.path.read_text(), end="")
        frames,metric,value
        20,train/cumulative_cost,1.5
        40,train/cumulative_cost,3.0
        >>> f.truncate(20)  # resume from the checkpoint at frame 20: one row dropped
        1
        >>> print(f.path.read_text(), end="")
        frames,metric,value
        20,train/cumulative_cost,1.5
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def append(self, frames: int, values: Mapping[str, float]) -> None:
        """Write one row per non-NaN value of ``values``, all at step ``frames``."""
        rows = [(int(frames), name, repr(float(v))) for name, v in values.items()
                if not math.isnan(v)]
        if not rows:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        with self.path.open("a", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            if new:
                writer.writerow(COLUMNS)
            writer.writerows(rows)

    def truncate(self, frames: int) -> int:
        """Keep the rows logged at or before ``frames``; returns how many were dropped.

        A resumed run calls this with its checkpoint's frame (it logs the later rows again); a
        fresh run with 0, which empties a stale file left in its directory. A torn last line
        (a run killed mid-write) is dropped too. A missing file stays missing.
        """
        if not self.path.exists():
            return 0
        with self.path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        kept = [row for row in rows[1:] if _at_or_before(row, frames)]
        dropped = len(rows[1:]) - len(kept)
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(COLUMNS)
            writer.writerows(kept)
        tmp.replace(self.path)  # atomic: a crash here leaves the old or the new file
        if dropped:
            log.info("%s: dropped %d row(s) logged after frame %d", self.path, dropped, frames)
        return dropped


def _at_or_before(row: list[str], frames: int) -> bool:
    """Whether ``row`` is a complete ``frames,metric,value`` row logged at or before ``frames``."""
    if len(row) != len(COLUMNS):
        return False
    try:
        float(row[2])
        return int(row[0]) <= frames
    except ValueError:
        return False
