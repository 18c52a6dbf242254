"""The training progress bar, whose ETA uses the rate after the warm-up.

Warm-up steps take random actions and skip the updates, so they run many times faster than
training steps; an average over the whole run so far would promise a far too early end.

Written to a terminal, the bar redraws itself in place; written to a file or a pipe (a batch
job's log) every redraw is one more line, so it redraws at most every
:data:`NON_TTY_MININTERVAL_S` seconds there. Log lines printed while it is shown go above it
(:func:`logging_above`), not into it.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from tqdm.auto import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from coxq_torchrl import _compat

__all__ = ["NON_TTY_MININTERVAL_S", "logging_above", "make_progress_bar", "restart_rate"]

# Seconds between two redraws when the bar is not written to a terminal.
NON_TTY_MININTERVAL_S = 5.0
# The loggers whose console lines would otherwise land inside the bar: the root logger (the
# trainer's and hydra's lines) and TorchRL's own, which does not propagate to the root.
CONSOLE_LOGGERS = ("", "torchrl")


def _is_terminal(file) -> bool:
    isatty = getattr(file, "isatty", None)
    return bool(isatty is not None and isatty())


def make_progress_bar(total: int, initial: int, enabled: bool, **kwargs) -> tqdm:
    """A frames bar whose rate is the plain average since :func:`restart_rate` (smoothing=0).

    Off a terminal (``file``, default ``sys.stderr``, is not a tty) it redraws at most every
    :data:`NON_TTY_MININTERVAL_S` seconds unless ``mininterval`` is given.

    Examples:
        >>> import io
        >>> make_progress_bar(100, 0, enabled=True, file=io.StringIO()).mininterval
        5.0
    """
    file = kwargs.pop("file", None) or sys.stderr
    kwargs.setdefault("mininterval", 0.1 if _is_terminal(file) else NON_TTY_MININTERVAL_S)
    return tqdm(total=total, initial=initial, disable=not enabled, unit="frames", file=file,
                dynamic_ncols=True, smoothing=0, **kwargs)


@contextmanager
def logging_above(bar: tqdm, loggers: tuple[str, ...] = CONSOLE_LOGGERS) -> Iterator[None]:
    """While ``bar`` is shown, console log lines of ``loggers`` are written above it.

    Their console handlers write through ``tqdm.write`` (which clears the bar, writes the line
    and redraws the bar); file handlers are left as they are. A disabled bar changes nothing.
    """
    if bar.disable:
        yield
        return
    with logging_redirect_tqdm([logging.getLogger(name) for name in loggers],
                               tqdm_class=type(bar)):
        yield


def restart_rate(bar: tqdm) -> None:
    """Measure the rate (and so the ETA) from now on, e.g. once the warm-up is over.

    Examples:
        >>> import io
        >>> bar = make_progress_bar(100, 0, enabled=True, file=io.StringIO())
        >>> bar.update(40)
        >>> restart_rate(bar)
        >>> bar.format_dict["initial"], bar.format_dict["elapsed"] < 1
        (40, True)
        >>> bar.close()
    """
    bar.initial = bar.n
    if bar.disable:
        return
    bar.start_t = bar.last_print_t = _compat.tqdm_time(bar)
    bar.last_print_n = bar.n
