"""The one switch between the hand-written kernels and their plain-autograd references.

On (the default), the losses and the exploration module run the fast paths of
:mod:`coxq_torchrl.kernels`; off, the same quantities by the readable definitions: TorchRL's
``vmap`` over the critic ensembles, ``torch.sort``, the pairwise quantile Huber loss of
:mod:`coxq_torchrl.functional` and autograd for every gradient (the exploration shift's too).
The two agree to float32 rounding (``tests/test_kernels.py`` compares one update and the
shift). The switch is read at every call, so it can be flipped between calls; a compiled
graph guards on it (flipping it recompiles). The environment variable ``COXQ_TORCHRL_KERNELS``
(``"1"`` or ``"0"``) sets it when the package is imported, which also reaches collector worker
processes.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["ENV_VAR", "enabled", "set_enabled", "use_kernels"]

ENV_VAR = "COXQ_TORCHRL_KERNELS"


def _from_environment(value: str | None) -> bool:
    """The switch's initial state from the environment variable's value (unset: on)."""
    if value is None:
        return True
    if value not in ("0", "1"):
        raise ValueError(
            f"{ENV_VAR} must be '1' (hand-written kernels) or '0' (plain-autograd reference "
            f"paths), got {value!r}."
        )
    return value == "1"


_ENABLED = _from_environment(os.environ.get(ENV_VAR))


def enabled() -> bool:
    """Whether the hand-written kernels run (``True``) or the reference paths (``False``).

    Examples:
        >>> enabled()
        True
    """
    return _ENABLED


def set_enabled(value: bool) -> bool:
    """Turn the kernels on or off for every later call in this process; returns the old state.

    Examples:
        >>> previous = set_enabled(False)
        >>> enabled(), previous
        (False, True)
        >>> _ = set_enabled(previous)
    """
    global _ENABLED
    if not isinstance(value, bool):
        raise ValueError(f"kernels.set_enabled takes a bool, got {value!r}.")
    previous, _ENABLED = _ENABLED, value
    return previous


@contextmanager
def use_kernels(value: bool) -> Iterator[None]:
    """:func:`set_enabled` for the duration of a ``with`` block (restored on exit).

    Examples:
        >>> with use_kernels(False):
        ...     enabled()
        False
        >>> enabled()
        True
    """
    previous = set_enabled(value)
    try:
        yield
    finally:
        set_enabled(previous)
