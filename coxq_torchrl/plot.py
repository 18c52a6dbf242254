"""``coxq-plot``: learning curves and a summary table from ``train_coxq.py`` run directories.

Usage::

    coxq-plot multirun/2026-12-13/10-00-00            # a sweep: every job dir below it
    coxq-plot outputs/ multirun/ --out plots/ --dpi 150
    coxq-plot multirun/... --group-by algo.name       # one curve per algorithm
    coxq-plot multirun/... --group-by algo.name,env.name --band std
    coxq-plot multirun/... --group-by ""              # every run in one group

A *run dir* is a directory holding ``.hydra/config.yaml`` (the resolved job config) and
``logs/`` (TorchRL's ``CSVLogger`` output, ``logs/<exp_name>/scalars/<metric>.csv`` with lines
``step,value``, the step being the number of collected frames). Every run dir below the given
paths is found (hydra's ``outputs/DATE/TIME/`` and ``multirun/DATE/TIME/<job>/`` layouts alike).
A dir with ``.hydra/config.yaml`` but no ``logs/`` (e.g. the hydra dir of a ``checkpoint.resume``
call, which logs into the run it continues) is not a run.

Written to ``--out`` (default ``./plots``):

- ``eval_return.png``: ``eval/return`` against frames;
- ``eval_cost.png``: ``eval/cost`` against frames, with a dashed line at the limit D
  (``env.cost_limit``);
- ``cumulative_cost.png``: ``train/cumulative_cost`` (Σ cost of every collected transition) with,
  dashed in the same colour, the group's budget line D × episodes (``train/budget_cumulative``);
- ``summary.csv``: per group ``n_seeds``, the final eval return, eval cost and cumulative cost
  (mean, std and the half-width of a 95 % Student-t confidence interval for the mean, over
  seeds), the final budget, the peak training episode cost after warm-up and the training
  loop's seconds (means);
- ``runs.csv``: the same final values per run (one row per seed), with the final
  ``eval/episode_length``.

Grouping: runs whose configs agree on every ``--group-by`` key form a group (one curve). The
default keys are all config keys except ``seed``, ``checkpoint.*``, ``logger.*``,
``progress_bar``, ``threads`` and ``device``, so runs that differ only in their seed are grouped
together. Groups are labelled by the fewest differing keys that tell them apart, ``*.name`` keys
first (``algo.name=coxq`` rather than every ``algo.*`` key that comes with the algorithm).

Aggregation over the seeds of a group (:func:`aggregate`): the seeds are aligned on the union of
their logged steps, restricted to the range that *every* seed covers (from the largest first step
to the smallest last step), each seed linearly interpolated onto that grid without
extrapolation, so every plotted point is a mean over all n seeds. Seeds of one config log at the
same steps, where nothing is interpolated. The curve is the mean; the shaded band is the min–max
over seeds (``--band minmax``, the default) or mean ± std (``--band std``, population std,
``ddof=0``); the figure titles say which. ``summary.csv`` takes each seed's *last logged* value
(not interpolated) and the same population std; its confidence intervals use the sample std
(``ddof=1``): ``mean ± t_{0.975, n-1} · s / √n``.

Missing data: a run without a figure's metric is left out of that figure with a warning; a figure
whose metric no run has is an error (``ValueError``; the CLI exits with its message). A run with
no CSV scalars at all is skipped with a warning unless no run loads. matplotlib is an optional
extra (``pip install coxq-torchrl[plot]``); figures use the Agg canvas, never a display.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "Aggregate",
    "Group",
    "Run",
    "aggregate",
    "ci95_halfwidth",
    "find_runs",
    "group_runs",
    "load_run",
    "main",
    "make_figures",
    "per_run",
    "plot_groups",
    "summarize",
    "t_quantile_975",
    "write_runs",
    "write_summary",
]

log = logging.getLogger(__name__)

Series = tuple[np.ndarray, np.ndarray]

# config keys that never define a group by default (bookkeeping, not the experiment)
EXCLUDED_KEYS = ("seed", "progress_bar", "threads", "device")
EXCLUDED_PREFIXES = ("checkpoint.", "logger.")

EVAL_RETURN = "eval/return"
EVAL_COST = "eval/cost"
EVAL_LENGTH = "eval/episode_length"
CUMULATIVE_COST = "train/cumulative_cost"
BUDGET = "train/budget_cumulative"
EPISODES = "train/episodes"

EPISODE_COST = "train/episode_cost"
TIMERS = ("time/collect_s", "time/update_s", "time/eval_s")  # cumulative seconds per phase

BANDS = {"minmax": "min–max over seeds", "std": "mean ± std over seeds"}
SUMMARY_FIELDS = (
    "group", "n_seeds", "seeds", "cost_limit", "final_frames",
    "final_eval_return_mean", "final_eval_return_std", "final_eval_return_ci95",
    "final_eval_cost_mean", "final_eval_cost_std", "final_eval_cost_ci95",
    "final_cumulative_cost_mean", "final_cumulative_cost_std", "final_cumulative_cost_ci95",
    "final_budget_cumulative_mean", "peak_train_episode_cost_mean", "loop_time_s_mean", "runs",
)
RUN_FIELDS = (
    "group", "seed", "final_frames", "final_eval_return", "final_eval_cost",
    "final_eval_episode_length", "final_cumulative_cost", "final_budget_cumulative",
    "peak_train_episode_cost", "loop_time_s", "run",
)
# two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1..30 (scipy.stats.t.ppf, 6 digits)
_T975 = (12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004,
         2.262157, 2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905,
         2.109816, 2.100922, 2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899,
         2.059539, 2.055529, 2.051831, 2.048407, 2.045230, 2.042272)
_Z975 = 1.959963984540054
_UNSET = object()
_INSTALL_HINT = "coxq-plot needs matplotlib: pip install coxq-torchrl[plot]"


# ---------------------------------------------------------------------------- data
@dataclass
class Run:
    """One training run: its directory, resolved config and logged scalars.

    Attributes:
        path: the run directory.
        config: the job config (``.hydra/config.yaml``) as a nested dict.
        metrics: metric name (e.g. ``"eval/return"``) -> ``(steps, values)``, two float64
            arrays sorted by step with one value per step (the last one logged there).
    """

    path: Path
    config: dict[str, Any]
    metrics: dict[str, Series] = field(default_factory=dict)

    def get(self, key: str, default: Any = None) -> Any:
        """The config value at a dotted ``key`` (``"env.cost_limit"``), or ``default``."""
        value = _lookup(self.config, key)
        return default if value is _UNSET else value

    @property
    def seed(self) -> Any:
        """The run's ``seed`` (``None`` when its config has none)."""
        return self.get("seed")

    @property
    def cost_limit(self) -> float | None:
        """The episodic cost limit D (``env.cost_limit``, else the task registry's), or ``None``."""
        value = self.get("env.cost_limit")
        if value is None and self.get("env.name") is not None:
            # The job config leaves D unset (null) when the run used the task's own limit.
            from coxq_torchrl.envs import available_envs, get_task

            name = self.get("env.name")
            value = get_task(name).cost_limit if name in available_envs() else None
        return None if value is None else float(value)

    def series(self, metric: str) -> Series | None:
        """``(steps, values)`` of ``metric``, or ``None`` when the run did not log it."""
        return self.metrics.get(metric)


@dataclass
class Group:
    """Runs that share every grouping key (usually: the seeds of one configuration).

    Attributes:
        label: a short name for legends and ``summary.csv`` (e.g. ``"algo.name=coxq"``).
        values: the grouping keys and the value the group's runs share for each.
        runs: the runs, by integer seed (ascending; runs in several folders may be found out
            of seed order), then any others in discovery order.
    """

    label: str
    values: dict[str, Any]
    runs: list[Run]

    @property
    def seeds(self) -> list[Any]:
        """The seeds of the group's runs, in run order."""
        return [run.seed for run in self.runs]

    @property
    def cost_limits(self) -> list[float]:
        """The distinct limits D of the group's runs, sorted."""
        return sorted({run.cost_limit for run in self.runs if run.cost_limit is not None})


@dataclass(frozen=True)
class Aggregate:
    """Seeds of one metric aligned on a common step grid (see :func:`aggregate`)."""

    steps: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n: int
    band: str


# ---------------------------------------------------------------------------- discovery
def _is_run_dir(path: Path) -> bool:
    return (path / ".hydra" / "config.yaml").is_file() and (path / "logs").is_dir()


def _natural_key(path: Path) -> list[Any]:
    # multirun job dirs 0, 1, ..., 10 in numeric order
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", str(path))]


def find_runs(paths: Iterable[str | os.PathLike[str]] | str | os.PathLike[str]) -> list[Path]:
    """Every run dir at or below ``paths``.

    A run dir holds ``.hydra/config.yaml`` and ``logs/``; the search does not descend into run
    dirs nor into hidden dirs. Each path must exist and contain at least one run.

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
            hint = (f"; {config_only} dir(s) have .hydra/config.yaml but no logs/ "
                    "(logger.backend='' or a resume call?)" if config_only else "")
            raise ValueError(
                f"{top}: no run directories found (a run dir holds .hydra/config.yaml and "
                f"logs/){hint}"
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
    return container


def _scalars_dir(run_dir: Path, config: dict[str, Any]) -> Path:
    logs = run_dir / "logs"
    candidates = sorted(p for p in logs.iterdir() if (p / "scalars").is_dir())
    exp_name = _lookup(config, "logger.exp_name")
    if exp_name in (_UNSET, None):
        exp_name = (f"{_lookup(config, 'algo.name')}_{_lookup(config, 'env.name')}"
                    f"_seed{_lookup(config, 'seed')}")
    for cand in candidates:
        if cand.name == exp_name:
            return cand / "scalars"
    if len(candidates) == 1:
        return candidates[0] / "scalars"
    if not candidates:
        backend = _lookup(config, "logger.backend")
        raise ValueError(
            f"{run_dir}: no CSV scalars under logs/ (logger.backend is "
            f"{backend if backend is not _UNSET else 'unknown'!r}; coxq-plot reads the csv "
            "backend's logs/<exp_name>/scalars/)"
        )
    raise ValueError(
        f"{run_dir}: several experiments under logs/ ({', '.join(c.name for c in candidates)}) "
        f"and none is named {exp_name!r}"
    )


def _read_scalar_csv(path: Path) -> Series:
    steps: list[float] = []
    values: list[float] = []
    with path.open(newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row:
                continue
            try:
                if len(row) != 2:
                    raise ValueError(row)
                step, value = float(row[0]), float(row[1])
            except ValueError:
                log.warning("%s:%d: skipping malformed line %r", path, lineno, ",".join(row))
                continue
            if math.isnan(value):
                continue
            steps.append(step)
            values.append(value)
    if not steps:
        return np.empty(0), np.empty(0)
    # one value per step, the last one logged there (an appending logger may repeat steps)
    last: dict[float, float] = dict(zip(steps, values, strict=True))
    order = sorted(last)
    return np.asarray(order, dtype=np.float64), np.asarray([last[s] for s in order])


def load_run(run_dir: str | os.PathLike[str]) -> Run:
    """Read one run dir: its config and every CSV scalar it logged.

    The scalars are read from ``logs/<exp_name>/scalars/**.csv`` (``exp_name`` as the trainer
    names it: ``logger.exp_name`` or ``<algo.name>_<env.name>_seed<seed>``; the only
    experiment there otherwise). NaN values and malformed lines (a warning) are dropped;
    repeated steps keep their last value.

    Args:
        run_dir: a dir holding ``.hydra/config.yaml`` and ``logs/``.

    Returns:
        the :class:`Run`; metrics with no value are left out of ``Run.metrics``.

    Raises:
        ValueError: ``run_dir`` is not a run dir, its config is unreadable, or it holds no
            CSV scalars (or several unrelated experiments).
    """
    path = Path(run_dir)
    if not _is_run_dir(path):
        raise ValueError(f"{path}: not a run dir (needs .hydra/config.yaml and logs/)")
    config = _load_config(path)
    scalars = _scalars_dir(path, config)
    metrics: dict[str, Series] = {}
    for csv_path in sorted(scalars.rglob("*.csv")):
        name = csv_path.relative_to(scalars).with_suffix("").as_posix()
        steps, values = _read_scalar_csv(csv_path)
        if steps.size:
            metrics[name] = (steps, values)
    if not metrics:
        raise ValueError(f"{path}: no logged scalar under {scalars}")
    return Run(path=path, config=config, metrics=metrics)


# ---------------------------------------------------------------------------- grouping
def _lookup(config: Any, key: str) -> Any:
    node = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _UNSET
        node = node[part]
    return node


def _flatten(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))  # an empty mapping has no leaf
        else:
            out[name] = value
    return out


def _excluded(key: str) -> bool:
    return key in EXCLUDED_KEYS or (key + ".").startswith(EXCLUDED_PREFIXES)


def _canonical(value: Any) -> str:
    if value is _UNSET:
        return "<unset>"
    return json.dumps(value, sort_keys=True, default=str)


def _format(value: Any) -> str:
    if value is _UNSET:
        return "<unset>"
    if isinstance(value, str):
        return value
    return json.dumps(value, default=str)


def _minimal_label_keys(keys: list[str], signatures: list[dict[str, str]]) -> list[str]:
    # Greedy: keep a key only if the groups the kept keys cannot yet tell apart differ in it.
    ordered = sorted(keys, key=lambda k: (not (k == "name" or k.endswith(".name")), keys.index(k)))
    kept: list[str] = []
    for key in ordered:
        seen: dict[tuple[str, ...], str] = {}
        for sig in signatures:
            prefix = tuple(sig[k] for k in kept)
            if seen.setdefault(prefix, sig[key]) != sig[key]:
                kept.append(key)
                break
    return sorted(kept, key=keys.index)


def _seed_key(run: Run) -> tuple[int, int]:
    """Integer seeds first, ascending; other seeds after them (a stable sort keeps their order)."""
    seed = run.seed
    is_int = isinstance(seed, int) and not isinstance(seed, bool)
    return (0, seed) if is_int else (1, 0)


def group_runs(runs: Sequence[Run], group_by: Sequence[str] | None = None) -> list[Group]:
    """Group runs that agree on every ``group_by`` key (dotted config keys).

    Args:
        runs: the loaded runs.
        group_by: the keys defining a group; ``None`` (default): every config key except
            ``seed``, ``checkpoint.*``, ``logger.*``, ``progress_bar``, ``threads``, ``device``
            (so seeds of one configuration form one group); ``[]``: all runs in one group.
            A key may name a sub-config (``env.kwargs``); a run without the key counts as
            ``<unset>``.

    Returns:
        the groups, in order of their first run; within a group, runs by seed. Labels name
        the keys that differ between groups (with the default keys, the fewest that tell the
        groups apart, ``*.name`` keys first); a single group is labelled by its
        ``algo.name``/``env.name`` (default) or by the given keys.

    Raises:
        ValueError: ``runs`` is empty, or a ``group_by`` key is in no run's config.
    """
    if not runs:
        raise ValueError("no runs to group")
    if group_by is None:
        keys: dict[str, None] = {}
        for run in runs:
            keys.update(dict.fromkeys(k for k in _flatten(run.config) if not _excluded(k)))
        key_list = list(keys)
    else:
        key_list = list(dict.fromkeys(k.strip() for k in group_by if k.strip()))
        for key in key_list:
            if all(_lookup(run.config, key) is _UNSET for run in runs):
                known = ", ".join(sorted({k.split(".")[0] for r in runs for k in r.config}))
                raise ValueError(f"unknown group-by key {key!r}: in no run's config "
                                 f"(top-level keys: {known})")
    buckets: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        sig = tuple(_canonical(_lookup(run.config, k)) for k in key_list)
        buckets.setdefault(sig, []).append(run)
    signatures = [dict(zip(key_list, sig, strict=True)) for sig in buckets]
    differing = [k for k in key_list if len({s[k] for s in signatures}) > 1]
    if group_by is None:
        label_keys = _minimal_label_keys(differing, signatures)
        if not label_keys:
            label_keys = [k for k in ("algo.name", "env.name") if k in key_list]
    else:
        label_keys = differing or key_list
    groups = []
    for members in buckets.values():
        first = members[0].config
        values = {k: _lookup(first, k) for k in key_list}
        label = ", ".join(f"{k}={_format(values[k])}" for k in label_keys) or "all runs"
        seeds = [r.seed for r in members]
        if len(set(map(_canonical, seeds))) < len(seeds):
            log.warning("group %s: several runs share a seed (%s); each counts as one seed",
                        label, seeds)
        groups.append(Group(label=label, values=values, runs=sorted(members, key=_seed_key)))
    return groups


# ---------------------------------------------------------------------------- aggregation
def aggregate(series: Sequence[Series], band: str = "minmax") -> Aggregate:
    """Mean and band over seeds, aligned on a common step grid.

    The grid is the union of the seeds' steps within the range every seed covers
    (largest first step to smallest last step); each seed is linearly interpolated onto it
    (``np.interp``, no extrapolation).

    Args:
        series: one ``(steps, values)`` pair per seed, steps increasing.
        band: ``"minmax"`` (lower/upper = min/max over seeds) or ``"std"`` (mean ± population
            std, ``ddof=0``).

    Returns:
        the :class:`Aggregate`.

    Raises:
        ValueError: no series, an empty series, an unknown band, or seeds whose step ranges
            do not overlap.

    Examples:
        >>> a = (np.array([0.0, 10.0]), np.array([0.0, 10.0]))
        >>> b = (np.array([0.0, 5.0, 10.0, 20.0]), np.array([2.0, 2.0, 2.0, 9.0]))
        >>> agg = aggregate([a, b])
        >>> agg.steps.tolist(), agg.mean.tolist(), agg.lower.tolist(), agg.upper.tolist()
        ([0.0, 5.0, 10.0], [1.0, 3.5, 6.0], [0.0, 2.0, 2.0], [2.0, 5.0, 10.0])
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    if not series:
        raise ValueError("no series to aggregate")
    cleaned = []
    for steps, values in series:
        steps, values = np.asarray(steps, dtype=np.float64), np.asarray(values, dtype=np.float64)
        if steps.shape != values.shape or steps.ndim != 1:
            raise ValueError(f"steps and values must be 1-d and equal length: {steps.shape}, "
                             f"{values.shape}")
        if not steps.size:
            raise ValueError("an empty series")
        order = np.argsort(steps, kind="stable")
        cleaned.append((steps[order], values[order]))
    start = max(s[0] for s, _ in cleaned)
    stop = min(s[-1] for s, _ in cleaned)
    if start > stop:
        raise ValueError(f"the seeds' step ranges do not overlap (latest start {start:g} > "
                         f"earliest end {stop:g})")
    grid = np.unique(np.concatenate([s[(s >= start) & (s <= stop)] for s, _ in cleaned]))
    stacked = np.stack([np.interp(grid, s, v) for s, v in cleaned])
    mean = stacked.mean(axis=0)
    if band == "minmax":
        lower, upper = stacked.min(axis=0), stacked.max(axis=0)
    else:
        std = stacked.std(axis=0)
        lower, upper = mean - std, mean + std
    return Aggregate(steps=grid, mean=mean, lower=lower, upper=upper, n=len(cleaned), band=band)


def _budget_series(run: Run) -> Series | None:
    """``train/budget_cumulative``, else D × ``train/episodes`` (older runs), else ``None``."""
    budget = run.series(BUDGET)
    if budget is not None:
        return budget
    episodes = run.series(EPISODES)
    if episodes is not None and run.cost_limit is not None:
        return episodes[0], run.cost_limit * episodes[1]
    return None


def _collect(groups: Sequence[Group], metric: str, needed_for: str,
             getter: Callable[[Run], Series | None] | None = None) -> dict[int, list[Series]]:
    """Per group index, the series of the runs that have ``metric``; warn about the others."""
    getter = getter or (lambda run: run.series(metric))
    per_group: dict[int, list[Series]] = {}
    missing = []
    for i, group in enumerate(groups):
        for run in group.runs:
            s = getter(run)
            if s is None:
                missing.append(run)
            else:
                per_group.setdefault(i, []).append(s)
    if not per_group:
        raise ValueError(
            f"no run has the metric {metric!r}, needed for {needed_for} "
            f"(runs: {', '.join(str(r.path) for g in groups for r in g.runs)})"
            + ("; were evaluations disabled (eval.every_frames=0)?" if metric.startswith("eval/")
               else "")
        )
    for run in missing:
        log.warning("%s: no %r; left out of %s", run.path, metric, needed_for)
    return per_group


def _aggregate_groups(groups: Sequence[Group], per_group: dict[int, list[Series]], band: str,
                      needed_for: str) -> dict[int, Aggregate]:
    out = {}
    for i, series in per_group.items():
        lengths = {float(s[0][-1]) for s in series}
        if len(lengths) > 1:
            log.warning("group %s: seeds end at different frames (%s); %s stops at the "
                        "shortest", groups[i].label, sorted(lengths), needed_for)
        try:
            out[i] = aggregate(series, band)
        except ValueError as err:
            log.warning("group %s: %s; left out of %s", groups[i].label, err, needed_for)
    return out


# ---------------------------------------------------------------------------- figures
def _require_matplotlib():
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as err:
        raise ImportError(_INSTALL_HINT) from err
    return Figure, FigureCanvasAgg


def _new_axes(title: str, ylabel: str, band: str):
    Figure, FigureCanvasAgg = _require_matplotlib()
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    FigureCanvasAgg(fig)  # render with Agg; no pyplot, no display, no global state
    ax = fig.add_subplot()
    ax.set_title(f"{title}\nline: mean over seeds; shaded: {BANDS[band]}", fontsize=10)
    ax.set_xlabel("frames (collected transitions)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return fig, ax


def _colors(n: int) -> list[str]:
    import matplotlib

    cycle = matplotlib.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def _draw(ax, agg: Aggregate, color: str, label: str) -> None:
    marker = "o" if agg.steps.size <= 30 else None
    ax.plot(agg.steps, agg.mean, color=color, marker=marker, markersize=3.5, lw=1.6,
            label=f"{label} (n={agg.n})")
    ax.fill_between(agg.steps, agg.lower, agg.upper, color=color, alpha=0.2, lw=0)


def make_figures(groups: Sequence[Group], band: str = "minmax") -> dict[str, Figure]:
    """Build the three figures (not saved): file name -> matplotlib ``Figure``.

    ``eval_return.png``, ``eval_cost.png`` (a dashed ``axhline`` at each limit D of the runs,
    labelled ``cost limit D = …``) and ``cumulative_cost.png`` (per group the mean cumulative
    cost with its band and, dashed in the same colour, the mean budget D × episodes).

    Args:
        groups: from :func:`group_runs`; each keeps its colour in every figure.
        band: ``"minmax"`` or ``"std"`` (see :func:`aggregate`).

    Raises:
        ValueError: no groups, or a figure's metric (or the limit D) in no run.
        ImportError: matplotlib is not installed (``pip install coxq-torchrl[plot]``).
    """
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; choose one of {sorted(BANDS)}")
    if not groups:
        raise ValueError("no groups to plot")
    _require_matplotlib()
    colors = _colors(len(groups))
    figures: dict[str, Figure] = {}

    for fname, metric, title, ylabel in (
        ("eval_return.png", EVAL_RETURN, "Evaluation return", "eval return (mean of episodes)"),
        ("eval_cost.png", EVAL_COST, "Evaluation cost", "eval episodic cost (mean of episodes)"),
    ):
        aggs = _aggregate_groups(groups, _collect(groups, metric, fname), band, fname)
        fig, ax = _new_axes(title, ylabel, band)
        for i, agg in aggs.items():
            _draw(ax, agg, colors[i], groups[i].label)
        if metric == EVAL_COST:
            limits = sorted({d for g in groups for d in g.cost_limits})
            if not limits:
                raise ValueError("no run config has env.cost_limit (the limit D of "
                                 "eval_cost.png)")
            for d in limits:
                ax.axhline(d, color="black", ls="--", lw=1.2, label=f"cost limit D = {d:g}")
        ax.legend(fontsize=8)
        figures[fname] = fig

    fname = "cumulative_cost.png"
    aggs = _aggregate_groups(groups, _collect(groups, CUMULATIVE_COST, fname), band, fname)
    budgets = _aggregate_groups(
        groups, _collect(groups, BUDGET, fname, getter=_budget_series), band, fname)
    fig, ax = _new_axes("Cumulative collection cost vs. budget (dashed: D × episodes)",
                        "cumulative cost Σ c over collected transitions", band)
    for i, agg in aggs.items():
        _draw(ax, agg, colors[i], groups[i].label)
    for i, bud in budgets.items():
        ax.plot(bud.steps, bud.mean, color=colors[i], ls="--", lw=1.2,
                label=f"{groups[i].label}: budget D × episodes")
    ax.legend(fontsize=8)
    figures[fname] = fig
    return figures


# ---------------------------------------------------------------------------- summary
def t_quantile_975(df: int) -> float:
    """``t_{0.975, df}``, the two-sided 95 % quantile of Student's t with ``df`` >= 1.

    Tabulated for ``df`` <= 30; above, the Cornish-Fisher expansion to ``1/df³`` (within 2e-6
    of the exact quantile for every ``df`` > 30).
    """
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def ci95_halfwidth(values: Sequence[float] | np.ndarray) -> float:
    """Half-width of the two-sided 95 % Student-t confidence interval for the mean.

    ``t_{0.975, n-1} · s / √n`` with ``s`` the sample std (``ddof=1``) of the ``n`` values; the
    interval is ``mean ± half-width``. NaN for fewer than two values.
    """
    arr = np.asarray(values, dtype=np.float64)
    n = arr.size
    if n < 2:
        return math.nan
    return float(t_quantile_975(n - 1) * arr.std(ddof=1) / math.sqrt(n))


def _peak_episode_cost(run: Run) -> Series | None:
    """``train/episode_cost`` logged after the warm-up frames, as a one-point series of its max."""
    series = run.series(EPISODE_COST)
    if series is None:
        return None
    steps, values = series
    keep = steps > float(run.get("collector.warmup_frames", 0) or 0)
    if not keep.any():
        return None
    return steps[keep][-1:], values[keep].max(keepdims=True)


def _loop_time(run: Run) -> Series | None:
    """Seconds the training loop spent collecting, updating and evaluating (``time/*_s``)."""
    timers = [run.series(name) for name in TIMERS]
    if any(t is None for t in timers):
        return None
    return timers[0][0][-1:], np.asarray([sum(float(t[1][-1]) for t in timers)])


def _final(run: Run, getter: Callable[[Run], Series | None]) -> float:
    series = getter(run)
    return math.nan if series is None else float(series[1][-1])


def _getter(metric: str) -> Callable[[Run], Series | None]:
    return lambda run: run.series(metric)


def _finals(group: Group, getter: Callable[[Run], Series | None]) -> np.ndarray:
    """Each run's last logged value, over the runs that have the series."""
    return np.asarray([v for v in (_final(r, getter) for r in group.runs) if not math.isnan(v)])


def _mean(arr: np.ndarray) -> float:
    return float(arr.mean()) if arr.size else math.nan


def _std(arr: np.ndarray) -> float:
    return float(arr.std()) if arr.size else math.nan


def summarize(groups: Sequence[Group]) -> list[dict[str, Any]]:
    """One row per group with the columns of ``summary.csv`` (``SUMMARY_FIELDS``).

    ``final_*`` take each run's last logged value (not interpolated) of ``eval/return``,
    ``eval/cost``, ``train/cumulative_cost`` and the budget; means and population stds
    (``ddof=0``) are over the runs that logged the metric (NaN when none did). ``*_ci95`` is
    the half-width of the 95 % Student-t interval for the mean (:func:`ci95_halfwidth`, sample
    std, ``ddof=1``; NaN with one run). ``peak_train_episode_cost_mean`` is the mean over runs
    of each run's largest ``train/episode_cost`` logged after ``collector.warmup_frames``;
    ``loop_time_s_mean`` the mean of each run's ``time/collect_s + time/update_s +
    time/eval_s`` (the training loop's seconds, without start-up).
    ``final_frames`` is the largest last step of the group's runs (over those metrics).
    """
    rows = []
    for group in groups:
        ret = _finals(group, _getter(EVAL_RETURN))
        cost = _finals(group, _getter(EVAL_COST))
        cum = _finals(group, _getter(CUMULATIVE_COST))
        last_steps = [s[0][-1] for r in group.runs for m in (EVAL_RETURN, EVAL_COST,
                      CUMULATIVE_COST) if (s := r.series(m)) is not None]
        limits = group.cost_limits
        rows.append({
            "group": group.label,
            "n_seeds": len(group.runs),
            "seeds": " ".join(_format(s) for s in group.seeds),
            "cost_limit": (limits[0] if len(limits) == 1
                           else " ".join(f"{d:g}" for d in limits) or math.nan),
            "final_frames": int(max(last_steps)) if last_steps else math.nan,
            "final_eval_return_mean": _mean(ret),
            "final_eval_return_std": _std(ret),
            "final_eval_return_ci95": ci95_halfwidth(ret),
            "final_eval_cost_mean": _mean(cost),
            "final_eval_cost_std": _std(cost),
            "final_eval_cost_ci95": ci95_halfwidth(cost),
            "final_cumulative_cost_mean": _mean(cum),
            "final_cumulative_cost_std": _std(cum),
            "final_cumulative_cost_ci95": ci95_halfwidth(cum),
            "final_budget_cumulative_mean": _mean(_finals(group, _budget_series)),
            "peak_train_episode_cost_mean": _mean(_finals(group, _peak_episode_cost)),
            "loop_time_s_mean": _mean(_finals(group, _loop_time)),
            "runs": ";".join(_run_name(r) for r in group.runs),
        })
    return rows


def _run_name(run: Run) -> str:
    """The sweep folder and job of a run (e.g. ``toy/3``): published tables hold no machine path."""
    return "/".join(run.path.parts[-2:])


def per_run(groups: Sequence[Group]) -> list[dict[str, Any]]:
    """One row per run with the columns of ``runs.csv`` (``RUN_FIELDS``): the per-seed values
    behind :func:`summarize` (NaN where a run did not log the metric)."""
    rows = []
    for group in groups:
        for run in group.runs:
            last_steps = [s[0][-1] for m in (EVAL_RETURN, EVAL_COST, CUMULATIVE_COST)
                          if (s := run.series(m)) is not None]
            rows.append({
                "group": group.label,
                "seed": _format(run.seed),
                "final_frames": int(max(last_steps)) if last_steps else math.nan,
                "final_eval_return": _final(run, _getter(EVAL_RETURN)),
                "final_eval_cost": _final(run, _getter(EVAL_COST)),
                "final_eval_episode_length": _final(run, _getter(EVAL_LENGTH)),
                "final_cumulative_cost": _final(run, _getter(CUMULATIVE_COST)),
                "final_budget_cumulative": _final(run, _budget_series),
                "peak_train_episode_cost": _final(run, _peak_episode_cost),
                "loop_time_s": _final(run, _loop_time),
                "run": _run_name(run),
            })
    return rows


def _write_csv(rows: list[dict], fields: Sequence[str], path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_summary(groups: Sequence[Group], path: str | os.PathLike[str]) -> Path:
    """Write :func:`summarize` as CSV (floats in full precision) and return its path."""
    return _write_csv(summarize(groups), SUMMARY_FIELDS, path)


def write_runs(groups: Sequence[Group], path: str | os.PathLike[str]) -> Path:
    """Write :func:`per_run` as CSV (floats in full precision) and return its path."""
    return _write_csv(per_run(groups), RUN_FIELDS, path)


def plot_groups(groups: Sequence[Group], out_dir: str | os.PathLike[str], *,
                band: str = "minmax", dpi: int = 120, summary: bool = True) -> list[Path]:
    """Write the figures of :func:`make_figures` as PNGs, ``summary.csv`` and ``runs.csv``.

    Args:
        groups: from :func:`group_runs`.
        out_dir: created if needed; existing files of the same names are replaced.
        band: ``"minmax"`` or ``"std"``.
        dpi: resolution of the PNGs.
        summary: also write ``summary.csv`` (:func:`write_summary`) and ``runs.csv``
            (:func:`write_runs`).

    Returns:
        the written files: ``eval_return.png``, ``eval_cost.png``, ``cumulative_cost.png``,
        then ``summary.csv`` and ``runs.csv``.

    Raises:
        ValueError, ImportError: as :func:`make_figures`.
    """
    figures = make_figures(groups, band=band)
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
    return written


# ---------------------------------------------------------------------------- CLI
def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="coxq-plot",
        description="Plot learning curves (mean over seeds with a band) and a summary table "
                    "from train_coxq.py run directories.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Figures: eval_return.png, eval_cost.png, cumulative_cost.png; tables: "
               "summary.csv (per group), runs.csv (per run). Curves are means over seeds on "
               "the steps all seeds cover.")
    parser.add_argument("paths", nargs="+", metavar="RUN_DIR",
                        help="run dirs, or dirs below which to find them (multirun/, outputs/)")
    parser.add_argument("--out", default="plots", help="output dir (default: ./plots)")
    parser.add_argument(
        "--group-by", action="append", metavar="KEY[,KEY...]",
        help="dotted config keys defining a group (repeat or comma-separate; '' = one group). "
             "Default: every key except seed, checkpoint.*, logger.*, progress_bar, threads, "
             "device")
    parser.add_argument("--band", choices=sorted(BANDS), default="minmax",
                        help="shaded band: min-max over seeds (default) or mean ± std")
    parser.add_argument("--dpi", type=int, default=120, help="PNG resolution (default: 120)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    args = parser.parse_args(argv)
    if args.dpi < 1:
        parser.error(f"--dpi must be >= 1, got {args.dpi}")
    if args.group_by is not None:
        args.group_by = [k for item in args.group_by for k in item.split(",") if k.strip()]
    return args


def main(argv: list[str] | None = None) -> None:
    """The ``coxq-plot`` command: find, load, group and plot runs; print the written files."""
    args = _parse(argv)
    logging.basicConfig(level=logging.WARNING, format="coxq-plot: %(levelname)s: %(message)s")
    if args.verbose:
        log.setLevel(logging.INFO)
    try:
        _require_matplotlib()
        run_dirs = find_runs(args.paths)
        runs = []
        for run_dir in run_dirs:
            try:
                runs.append(load_run(run_dir))
            except ValueError as err:
                log.warning("skipping %s", err)
        if not runs:
            raise ValueError(f"none of the {len(run_dirs)} run dir(s) could be loaded")
        groups = group_runs(runs, args.group_by)
        log.info("%d run(s) in %d group(s): %s", len(runs), len(groups),
                 "; ".join(f"{g.label} (n={len(g.runs)})" for g in groups))
        written = plot_groups(groups, args.out, band=args.band, dpi=args.dpi)
    except (ValueError, ImportError) as err:
        raise SystemExit(f"coxq-plot: error: {err}") from None
    # The command's result goes to stdout; diagnostics stay on the root logger (stderr).
    report = logging.getLogger("coxq_torchrl.plot.report")
    report.propagate = False
    report.setLevel(logging.INFO)
    report.handlers = [logging.StreamHandler(sys.stdout)]
    report.info("coxq-plot: %d run(s), %d group(s); wrote:", len(runs), len(groups))
    for path in written:
        report.info("  %s", path)


if __name__ == "__main__":
    main()
