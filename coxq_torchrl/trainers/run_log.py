"""Where a training run's logged rows go: its history, ``metrics.csv`` and TorchRL's logger.

Every row is checked before it is written: a metric that
:data:`~coxq_torchrl.trainers.metrics.METRICS` does not document is a bug (``RuntimeError``),
and a non-finite value stops training (:class:`~coxq_torchrl.trainers.guards.TrainingDiverged`,
naming the frame and the last good checkpoint), except a NaN of a metric that may be
undefined in an interval (no episode ended, ...), which is left out of the row: a gap in
``metrics.csv`` and in the logger's series.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger, get_logger

from coxq_torchrl.trainers.guards import TrainingDiverged
from coxq_torchrl.trainers.metrics import MAY_BE_UNDEFINED, METRICS
from coxq_torchrl.trainers.metrics_file import FILE_NAME, MetricsFile

__all__ = ["RunLog", "make_logger"]


def make_logger(cfg: dict[str, Any], run_dir: Path) -> Logger | None:
    """TorchRL's logger of ``logger.backend`` (``None`` for ``""``), writing under
    ``<run_dir>/logs``; its experiment is ``logger.exp_name`` or ``<algo>_<env>_seed<seed>``."""
    lcfg = cfg["logger"]
    if not lcfg["backend"]:
        return None
    name = lcfg["exp_name"] or f"{cfg['algo']['name']}_{cfg['env']['name']}_seed{cfg['seed']}"
    kwargs = {}
    if lcfg["backend"] == "wandb":
        kwargs["project"] = lcfg["project"]
    return get_logger(lcfg["backend"], str(run_dir / "logs"), name, **kwargs)


class RunLog:
    """A run's logged rows: kept in :attr:`history`, appended to ``<run_dir>/metrics.csv``
    (whatever the logger) and sent to TorchRL's logger of ``logger.backend``.

    Args:
        cfg: the run's validated config (its ``logger`` section, algorithm, env and seed).
        run_dir: the run directory.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> cfg = {"logger": {"backend": ""}}
        >>> log = RunLog(cfg, Path(tempfile.mkdtemp()))
        >>> log.write(100, {"eval/return": 3.5, "train/episode_cost": float("nan")},
        ...           last_checkpoint=None)
        >>> log.history
        [{'frames': 100, 'eval/return': 3.5}]
    """

    def __init__(self, cfg: dict[str, Any], run_dir: Path) -> None:
        self.history: list[dict[str, float]] = []
        self.file = MetricsFile(run_dir / FILE_NAME)
        self.logger = make_logger(cfg, run_dir)

    def write(self, frames: int, values: dict[str, float], *, last_checkpoint: Path | None) -> None:
        """Log ``values`` at ``frames``.

        Raises:
            RuntimeError: a metric :data:`~coxq_torchrl.trainers.metrics.METRICS` lacks.
            TrainingDiverged: a non-finite value (other than an undefined one's NaN).
        """
        unknown = set(values) - set(METRICS)
        if unknown:
            raise RuntimeError(f"undocumented metrics {sorted(unknown)}; add them to METRICS.")
        bad = sorted(k for k, v in values.items() if not math.isfinite(v)
                     and not (math.isnan(v) and k in MAY_BE_UNDEFINED))
        if bad:
            raise TrainingDiverged(
                f"non-finite metrics {bad} at frame {frames}; training stopped, the last "
                f"good checkpoint is {last_checkpoint}."
            )
        # NaN = not defined in this interval (no episode ended, ...): a gap in the CSV.
        row = {k: v for k, v in values.items() if not math.isnan(v)}
        self.history.append({"frames": frames, **row})
        self.file.append(frames, row)
        if self.logger is not None:
            for name, value in row.items():
                self.logger.log_scalar(name, value, step=frames)

    def truncate(self, frames: int) -> None:
        """Cut ``metrics.csv`` back to ``frames`` (a resumed run logs the rows after it again)."""
        self.file.truncate(frames)

    def close(self) -> None:
        """Close the logger (wandb's run, TensorBoard's writer)."""
        if self.logger is not None and hasattr(self.logger, "close"):
            self.logger.close()
