"""Check that hydra can create a run's output directory before it tries to.

Hydra creates ``hydra.run.dir`` (``hydra.sweep.dir`` for a multirun) inside its job runner,
and a directory that cannot be created (``hydra.run.dir=/etc/passwd/x``) ends in a traceback
about ``os.mkdir``. ``coxq_torchrl/configs/config.yaml`` registers :class:`CheckRunDir` as a
hydra callback: before the run starts, it finds the nearest existing parent of the directory
and stops with a one-line error naming the path when that parent is not a writable directory.
Nothing is created by the check (the directory's name may hold a time stamp that hydra
resolves again when it creates it).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

__all__ = ["CheckRunDir", "run_dir_problem"]


def run_dir_problem(path: str | Path) -> str | None:
    """Why directory ``path`` cannot be created (or written), or ``None`` when it can.

    Examples:
        >>> run_dir_problem("/")
        >>> run_dir_problem("/dev/null/run")
        '/dev/null is not a directory'
    """
    path = Path(os.path.abspath(path))
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"{existing} is not a directory"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable" if existing == path else (
            f"its parent {existing} is not writable")
    return None


def _check(config: DictConfig, key: str) -> None:
    try:
        path = OmegaConf.select(config, key, throw_on_resolution_failure=True)
    except Exception:  # noqa: BLE001 - a value only hydra's job runner can resolve: it says why
        return
    if path is None:
        return
    problem = run_dir_problem(str(path))
    if problem is not None:
        raise SystemExit(f"cannot create the run directory {path} ({key}): {problem}.")


class CheckRunDir(Callback):
    """Hydra callback: a run (or sweep) directory that cannot be created stops the call in
    one line naming it, before hydra's job runner tries."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        _check(config, "hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _check(config, "hydra.sweep.dir")
