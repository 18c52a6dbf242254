"""The training progress bar, whose ETA uses the rate after the warm-up.

Warm-up steps take random actions and skip the updates, so they run many times faster than
training steps; an average over the whole run so far would promise a far too early end.
"""

from __future__ import annotations

from tqdm.auto import tqdm

__all__ = ["make_progress_bar", "restart_rate"]


def make_progress_bar(total: int, initial: int, enabled: bool, **kwargs) -> tqdm:
    """A frames bar whose rate is the plain average since :func:`restart_rate` (smoothing=0)."""
    return tqdm(total=total, initial=initial, disable=not enabled, unit="frames",
                dynamic_ncols=True, smoothing=0, **kwargs)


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
    bar.start_t = bar.last_print_t = bar._time()
    bar.last_print_n = bar.n
