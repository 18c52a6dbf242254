"""SIGINT/SIGTERM: finish the current step, save a checkpoint, stop with the signal's code."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

__all__ = ["Interrupted", "StopOnSignal"]


class Interrupted(Exception):  # noqa: N818 - names the event, as KeyboardInterrupt does
    """Training stopped on a signal after saving a checkpoint.

    Attributes:
        signum: the signal received.
        checkpoint: the checkpoint written before stopping.
        exit_code: ``128 + signum`` (130 for SIGINT, 143 for SIGTERM), the shell's convention.
    """

    def __init__(self, signum: int, checkpoint: Path) -> None:
        name = signal.Signals(signum).name
        super().__init__(f"stopped by {name}; checkpoint saved at {checkpoint}")
        self.signum, self.checkpoint = signum, checkpoint
        self.exit_code = 128 + signum


class StopOnSignal:
    """While active, SIGINT and SIGTERM only set :attr:`signum`; a second one acts as usual.

    The training loop polls :attr:`signum` after each step, so the step in progress finishes
    and the state saved is consistent. Outside the main thread (where Python cannot install
    handlers) it does nothing.

    Examples:
        >>> import os, signal
        >>> with StopOnSignal() as stop:
        ...     os.kill(os.getpid(), signal.SIGTERM)
        ...     stop.signum == signal.SIGTERM
        True
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            # Second signal: the user insists; restore the usual behaviour and re-deliver.
            self._restore()
            signal.raise_signal(signum)
            return
        self.signum = signum

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        self._restore()
