"""Run directories: finding them and reading their config and ``metrics.csv``.

A *run dir* holds ``.hydra/config.yaml`` (the resolved job config) and ``metrics.csv``, the tidy
``frames,metric,value`` file the trainer writes (:mod:`coxq_torchrl.trainers.metrics_file`,
docs/METRICS.md). Runs written before the trainer had that file (only the CSV logger's
``logs/<exp>/scalars/``) are not read.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["METRICS_FILE", "Run", "Series", "find_runs", "load_run", "lookup"]

log = logging.getLogger(__name__)

Series = tuple[np.ndarray, np.ndarray]

# The file name and columns of coxq_torchrl.trainers.metrics_file (not imported from there:
# reading runs must not import the trainer, torch and torchrl).
METRICS_FILE = "metrics.csv"
COLUMNS = ["frames", "metric", "value"]

BUDGET = "train/budget_cumulative"
EPISODES = "train/episodes"

UNSET = object()


def lookup(config: Any, key: str) -> Any:
    """The value at a dotted ``key`` of a nested dict, or :data:`UNSET`."""
    node = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return UNSET
        node = node[part]
    return node


@dataclass
class Run:
    """One training run: its directory, resolved config and logged scalars.

    Attributes:
        path: the run directory.
        config: the job config (``.hydra/config.yaml``) as a nested dict.
        metrics: metric name (e.g. ``"eval/return"``) -> ``(steps, values)``, two float64
            arrays sorted by step with one value per step (the last one logged there).

    Examples:
        >>> run = Run(Path("r"), {"seed": 3, "env": {"episode_cost_limit": 2}},
        ...           {"eval/cost": (np.array([10.0]), np.array([1.5]))})
        >>> run.seed, run.episode_cost_limit, run.get("env.name", "-"), run.series("eval/cost")[1]
        (3, 2.0, '-', array([1.5]))
        >>> toy = Run(Path("t"), {"env": {"name": "ToyHazard-v0", "gamma": None}})
        >>> toy.episode_cost_limit, toy.gamma  # null in the job config: the registry's
        (2.0, 0.95)
    """

    path: Path
    config: dict[str, Any]
    metrics: dict[str, Series] = field(default_factory=dict)

    def get(self, key: str, default: Any = None) -> Any:
        """The config value at a dotted ``key`` (``"env.name"``), or ``default``."""
        value = lookup(self.config, key)
        return default if value is UNSET else value

    @property
    def seed(self) -> Any:
        """The run's ``seed`` (``None`` when its config has none)."""
        return self.get("seed")

    @property
    def episode_cost_limit(self) -> float | None:
        """The episodic cost limit D (``env.episode_cost_limit``; ``env.cost_limit`` in the job
        configs of runs made before the rename), else the task registry's, or ``None``."""
        value = self.get("env.episode_cost_limit", self.get("env.cost_limit"))
        return self._task_constant(value, "episode_cost_limit")

    @property
    def gamma(self) -> float | None:
        """The discount γ (``env.gamma``, else the task registry's), or ``None``."""
        return self._task_constant(self.get("env.gamma"), "gamma")

    def _task_constant(self, value: Any, name: str) -> float | None:
        if value is None and self.get("env.name") is not None:
            # The job config leaves a task constant unset (null) when the run used the task's.
            from coxq_torchrl.envs import available_envs, get_task

            task = self.get("env.name")
            value = getattr(get_task(task), name) if task in available_envs() else None
        return None if value is None else float(value)

    def series(self, metric: str) -> Series | None:
        """``(steps, values)`` of ``metric``, or ``None`` when the run did not log it."""
        return self.metrics.get(metric)

    def budget_series(self) -> Series | None:
        """``train/budget_cumulative``, else D × ``train/episodes``, else ``None``."""
        budget = self.series(BUDGET)
        if budget is not None:
            return budget
        episodes = self.series(EPISODES)
        if episodes is not None and self.episode_cost_limit is not None:
            return episodes[0], self.episode_cost_limit * episodes[1]
        return None


# ---------------------------------------------------------------------------- discovery
def _is_run_dir(path: Path) -> bool:
    return (path / ".hydra" / "config.yaml").is_file() and (path / METRICS_FILE).is_file()


def _natural_key(path: Path) -> list[Any]:
    # multirun job dirs 0, 1, ..., 10 in numeric order
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", str(path))]


def find_runs(paths: Iterable[str | os.PathLike[str]] | str | os.PathLike[str]) -> list[Path]:
    """Every run dir at or below ``paths``.

    A run dir holds ``.hydra/config.yaml`` and ``metrics.csv``; the search does not descend
    into run dirs nor into hidden dirs. Each path must exist and contain at least one run.

    Args:
        paths: run dirs or parents of them (a multirun sweep dir, an ``outputs/`` tree).

    Returns:
        the run dirs, without duplicates, in natural path order (job ``10`` after ``9``).

    Raises:
        ValueError: a path does not exist or holds no run dir (nor does ``paths`` name any).
    """
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    found: dict[Path, None] = {}
    n_paths = 0
    for raw in paths:
        n_paths += 1
        top = Path(raw)
        if not top.exists():
            raise ValueError(f"{top}: no such file or directory")
        if not top.is_dir():
            raise ValueError(f"{top}: not a directory (give run dirs or their parents)")
        runs, config_only = [], 0
        for dirpath, dirnames, _ in os.walk(top):
            here = Path(dirpath)
            if _is_run_dir(here):
                runs.append(here)
                dirnames[:] = []
                continue
            if (here / ".hydra" / "config.yaml").is_file():
                config_only += 1
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        if not runs:
            hint = (f"; {config_only} dir(s) have .hydra/config.yaml but no {METRICS_FILE} "
                    "(a resume call, which logs into the run it continues, or a run from "
                    f"before the trainer wrote {METRICS_FILE}?)" if config_only else "")
            raise ValueError(
                f"{top}: no run directories found (a run dir holds .hydra/config.yaml and "
                f"{METRICS_FILE}){hint}"
            )
        log.info("%s: %d run(s)", top, len(runs))
        for run in runs:
            found.setdefault(run.resolve(), None)
    if not n_paths:
        raise ValueError("no paths given")
    return sorted(found, key=_natural_key)


# ---------------------------------------------------------------------------- loading
def _load_config(run_dir: Path) -> dict[str, Any]:
    from omegaconf import OmegaConf

    path = run_dir / ".hydra" / "config.yaml"
    try:
        cfg = OmegaConf.load(path)
    except Exception as err:  # a malformed YAML file: name it
        raise ValueError(f"{path}: cannot read the config ({err})") from err
    try:
        container = OmegaConf.to_container(cfg, resolve=True)
    except Exception:  # an interpolation that needs hydra's resolvers: keep it literal
        container = OmegaConf.to_container(cfg, resolve=False)
    if not isinstance(container, dict):
        raise ValueError(f"{path}: expected a mapping, got {type(container).__name__}")
    _fill_key_defaults(container)
    return container


def _fill_key_defaults(config: dict[str, Any]) -> None:
    """Give a run made before a key existed that key's schema default, in place.

    A key the schema defaults (``optim.lr_cost_critic``, ``replay.cost_priority``, ...) is what
    such a run did, so it groups with newer runs that left the key at its default. Only keys
    whose section the config has are filled.
    """
    from coxq_torchrl.configs.schema import key_defaults

    for dotted, default in key_defaults().items():
        *parents, last = dotted.split(".")
        node = config
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and last not in node:
            node[last] = default


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return np.nan


def read_metrics(path: str | os.PathLike[str]) -> pd.DataFrame:
    """A ``metrics.csv`` as a tidy frame: ``frames`` (float64), ``metric`` (str), ``value``.

    Rows that are not ``frames,metric,value`` with numbers (a torn last line of a killed run)
    are dropped with a warning, NaN values silently (they are gaps); a step logged twice keeps
    its last value. Sorted by metric, then step.

    Raises:
        ValueError: the file lacks the ``frames,metric,value`` header.
    """
    path = Path(path)
    frame = pd.read_csv(path, dtype=str, keep_default_na=False, on_bad_lines="warn").fillna("")
    if list(frame.columns) != COLUMNS:
        raise ValueError(f"{path}: expected the header {','.join(COLUMNS)}, got "
                         f"{','.join(map(str, frame.columns))!r}")
    # Python's float, not pd.to_numeric: pandas' fast parser can lose the last bit of a repr.
    steps = frame["frames"].map(_float).astype(np.float64)
    values = frame["value"].map(_float).astype(np.float64)
    bad = steps.isna() | (values.isna() & (frame["value"].str.lower() != "nan")) | (
        frame["metric"] == "")
    for lineno in frame.index[bad][:5]:
        log.warning("%s:%d: skipping malformed line %r", path, lineno + 2,
                    ",".join(frame.loc[lineno]))
    tidy = pd.DataFrame({"frames": steps, "metric": frame["metric"], "value": values})
    tidy = tidy[~bad & values.notna()]
    tidy = tidy.drop_duplicates(["metric", "frames"], keep="last")
    return tidy.sort_values(["metric", "frames"], kind="stable").reset_index(drop=True)


def load_run(run_dir: str | os.PathLike[str]) -> Run:
    """Read one run dir: its config and every scalar in its ``metrics.csv``.

    Args:
        run_dir: a dir holding ``.hydra/config.yaml`` and ``metrics.csv``.

    Returns:
        the :class:`Run`; metrics with no value are left out of ``Run.metrics``.

    Raises:
        ValueError: ``run_dir`` is not a run dir, its config is unreadable, or its
            ``metrics.csv`` holds no value.
    """
    path = Path(run_dir)
    if not _is_run_dir(path):
        hint = (" (the run predates metrics.csv: coxq-plot no longer reads the CSV logger's "
                "logs/<exp>/scalars/)" if (path / "logs").is_dir() else "")
        raise ValueError(f"{path}: not a run dir (needs .hydra/config.yaml and "
                         f"{METRICS_FILE}){hint}")
    config = _load_config(path)
    tidy = read_metrics(path / METRICS_FILE)
    metrics: dict[str, Series] = {
        str(name): (part["frames"].to_numpy(np.float64), part["value"].to_numpy(np.float64))
        for name, part in tidy.groupby("metric", sort=True)
    }
    if not metrics:
        raise ValueError(f"{path}: no logged scalar in {METRICS_FILE}")
    return Run(path=path, config=config, metrics=metrics)
