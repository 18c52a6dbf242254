"""Grouping runs that share a configuration (the seeds of one experiment) and labelling groups.

Runs whose configs agree on every ``group_by`` key form a group (one curve). The default keys
are all config keys except ``seed``, ``checkpoint.*``, ``logger.*``, ``progress_bar``,
``threads`` and ``device``, so runs that differ only in their seed are grouped together. Groups
are labelled by the fewest differing keys that tell them apart, ``*.name`` keys first
(``algo.name=coxq`` rather than every ``algo.*`` key that comes with the algorithm).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from coxq_torchrl.analysis.runs import UNSET, Run, lookup

__all__ = [
    "EXCLUDED_KEYS",
    "EXCLUDED_PREFIXES",
    "Group",
    "format_value",
    "group_runs",
    "select_runs",
]

log = logging.getLogger(__name__)

# config keys that never define a group by default (bookkeeping, not the experiment)
EXCLUDED_KEYS = ("seed", "progress_bar", "threads", "device")
EXCLUDED_PREFIXES = ("checkpoint.", "logger.")


@dataclass
class Group:
    """Runs that share every grouping key (usually: the seeds of one configuration).

    Attributes:
        label: a short name for legends and ``summary.csv`` (e.g. ``"algo.name=coxq"``).
        values: the grouping keys and the value the group's runs share for each.
        runs: the runs, by integer seed (ascending; runs in several folders may be found out
            of seed order), then any others in discovery order.
        label_keys: the keys ``label`` names, in its order (``key=value`` each); empty when
            the label is not made of keys (``"all runs"``, or a name given with ``--name``).

    Examples:
        >>> from pathlib import Path
        >>> g = Group("algo.name=coxq", {"algo.name": "coxq"},
        ...           [Run(Path("a"), {"seed": 0}), Run(Path("b"), {"seed": 1})])
        >>> g.seeds, g.episode_cost_limits
        ([0, 1], [])
    """

    label: str
    values: dict[str, Any]
    runs: list[Run]
    label_keys: tuple[str, ...] = ()

    @property
    def seeds(self) -> list[Any]:
        """The seeds of the group's runs, in run order."""
        return [run.seed for run in self.runs]

    @property
    def episode_cost_limits(self) -> list[float]:
        """The distinct episodic limits D of the group's runs, sorted."""
        limits = (run.episode_cost_limit for run in self.runs)
        return sorted({d for d in limits if d is not None})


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
    if value is UNSET:
        return "<unset>"
    return json.dumps(value, sort_keys=True, default=str)


def format_value(value: Any) -> str:
    """A config value as labels and tables show it (strings bare, the rest as JSON)."""
    if value is UNSET:
        return "<unset>"
    if isinstance(value, str):
        return value
    return json.dumps(value, default=str)


def key_label(values: dict[str, Any], keys: Sequence[str]) -> str:
    """``"k1=v1, k2=v2"`` for ``keys`` (values as :func:`format_value` shows them); ``""``
    for no keys. Group labels are made of it, and a faceted figure's series too."""
    return ", ".join(f"{k}={format_value(values[k])}" for k in keys)


def split_condition(condition: str) -> tuple[str, str]:
    """``"KEY=VALUE"`` as ``(key, value)``, split at the first ``=`` (the value may hold more)."""
    key, sep, value = condition.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--where takes KEY=VALUE (a dotted config key, then a value), "
                         f"got {condition!r}")
    return key.strip(), value


def select_runs(runs: Sequence[Run], where: Sequence[str]) -> list[Run]:
    """The runs whose config matches every ``KEY=VALUE`` condition of ``where``.

    Conditions on one key are alternatives, conditions on different keys must all hold:
    ``["algo.name=coxq", "algo.name=orac", "seed=0"]`` keeps seed 0 of COX-Q and of ORAC.
    A value is compared with the config value as labels show it (:func:`format_value`: strings
    bare, the rest as JSON, e.g. ``true``, ``8.0``, ``[256, 256]``); a run without the key
    has the value ``<unset>``.

    Raises:
        ValueError: a condition without ``=``, a key in no run's config, or no run left (the
            message lists the values the runs have).

    Examples:
        >>> from pathlib import Path
        >>> runs = [Run(Path(a), {"algo": {"name": a}, "seed": 0}) for a in ("coxq", "orac", "sac")]
        >>> [r.path.name for r in select_runs(runs, ["algo.name=coxq", "algo.name=sac"])]
        ['coxq', 'sac']
    """
    wanted: dict[str, set[str]] = {}
    for condition in where:
        key, value = split_condition(condition)
        wanted.setdefault(key, set()).add(value)
    for key in wanted:
        if all(lookup(run.config, key) is UNSET for run in runs):
            raise ValueError(f"--where: key {key!r} is in no run's config")
    kept = [run for run in runs
            if all(format_value(lookup(run.config, k)) in v for k, v in wanted.items())]
    if not kept:
        found = {k: sorted({format_value(lookup(r.config, k)) for r in runs}) for k in wanted}
        raise ValueError(f"--where {sorted(where)} matches none of the {len(runs)} run(s); "
                         f"their values: {found}")
    return kept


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
            if all(lookup(run.config, key) is UNSET for run in runs):
                known = ", ".join(sorted({k.split(".")[0] for r in runs for k in r.config}))
                raise ValueError(f"unknown group-by key {key!r}: in no run's config "
                                 f"(top-level keys: {known})")
    buckets: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        sig = tuple(_canonical(lookup(run.config, k)) for k in key_list)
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
        values = {k: lookup(first, k) for k in key_list}
        label = key_label(values, label_keys) or "all runs"
        seeds = [r.seed for r in members]
        if len(set(map(_canonical, seeds))) < len(seeds):
            log.warning("group %s: several runs share a seed (%s); each counts as one seed",
                        label, seeds)
        groups.append(Group(label=label, values=values, runs=sorted(members, key=_seed_key),
                            label_keys=tuple(label_keys)))
    return groups
