"""The pieces every section of the config schema is built from: :class:`Section` (checks its
keys when built), :func:`key` (a field with the check of its value) and the checks themselves.

Each check takes a value of the field's type (OmegaConf has already checked the type) and
returns ``None`` when the value is allowed, else what is allowed, for the error message.

Examples:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Demo(Section):
    ...     PATH = "demo"
    ...     size: int = key(integer(1))
    >>> Demo(size=0)
    Traceback (most recent call last):
    ...
    coxq_torchrl.configs.section.ConfigError: config key 'demo.size' must be an integer >= 1, got 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from omegaconf import MISSING

__all__ = [
    "ConfigError",
    "Check",
    "Section",
    "key",
    "integer",
    "number",
    "choice",
    "int_or_null",
    "pair_or_null",
    "hidden_sizes",
    "device_name",
    "non_empty",
]


class ConfigError(ValueError):
    """A training config key is unknown, missing or has a value outside its allowed range."""


Check = Callable[[Any], str | None]  # what is allowed when the value is bad, else None


def integer(lo: int, hi: int | None = None) -> Check:
    def check(v):
        if hi is not None:
            return None if lo <= v <= hi else f"an integer in [{lo}, {hi}]"
        return None if v >= lo else f"an integer >= {lo}"

    return check


def number(lo=None, hi=None, lo_open=False, hi_open=False, null=False) -> Check:
    def check(v):
        if v is None and null:
            return None
        ok = v is not None and math.isfinite(v)
        if ok and lo is not None:
            ok = v > lo if lo_open else v >= lo
        if ok and hi is not None:
            ok = v < hi if hi_open else v <= hi
        if ok:
            return None
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        lo_s, hi_s = ("-inf" if lo is None else lo), ("inf" if hi is None else hi)
        return ("null or " if null else "") + f"a finite number in {left}{lo_s}, {hi_s}{right}"

    return check


def choice(*options: str) -> Check:
    def check(v):
        return None if v in options else f"one of {list(options)}"

    return check


def int_or_null(v):
    return None if v is None or v >= 1 else "null or an integer >= 1"


def pair_or_null(v):
    if v is None or (len(v) == 2 and all(math.isfinite(x) for x in v) and v[0] <= v[1]):
        return None
    return "null or a pair [lo, hi] of finite numbers with lo <= hi"


def hidden_sizes(v):
    return None if v and all(x >= 1 for x in v) else "a non-empty list of positive integers"


def device_name(v):
    return None if v in ("cpu", "cuda") or v.startswith("cuda:") else "'cpu', 'cuda' or 'cuda:N'"


def non_empty(v):
    return None if v else "a non-empty string"


def key(check: Check | None = None, default: Any = MISSING) -> Any:
    """A schema field: ``check(value)`` says what is allowed when the value is bad."""
    return field(default=default, metadata={"check": check})


@dataclass
class Section:
    """A config section: each key's own check when built, the rules between keys on request.

    Building a section (``OmegaConf.to_object`` builds every one) checks each key alone, against
    the ``check`` of its field. :meth:`validate` then checks the rules between the keys of this
    section and of the sections inside it (:meth:`relations`), for a config that is meant to be
    whole (the command line of a resumed run is checked key by key only).
    ``PATH`` is where the section sits in the config (``"optim"``), for the error messages.
    """

    PATH: ClassVar[str] = ""

    def __post_init__(self) -> None:
        # OmegaConf builds a section with every value MISSING for the schema itself.
        if any(getattr(self, f.name) == MISSING for f in fields(self)):
            return
        for f in fields(self):
            check = f.metadata.get("check")
            value = getattr(self, f.name)
            allowed = None if check is None else check(value)
            if allowed is not None:
                raise ConfigError(f"config key {self.dotted(f.name)!r} must be {allowed}, "
                                  f"got {value!r}.")

    def dotted(self, key: str) -> str:
        """The dotted config key of this section's ``key``."""
        return f"{self.PATH}.{key}" if self.PATH else key

    def relations(self) -> None:
        """Rules between this section's keys (none by default)."""

    def validate(self) -> None:
        """:meth:`relations` of the sections inside this one, then of this one."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Section):
                value.validate()
        self.relations()
