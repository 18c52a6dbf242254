"""Keep freed CPU memory inside the process (glibc), so fresh tensors do not page-fault.

A PyTorch CPU tensor is a ``malloc`` block. glibc serves a block above its mmap threshold
(128 KiB at start, then adapting) with a new ``mmap`` and gives it back to the kernel when it is
freed, and it trims the heap's top once more than its trim threshold is free there. The next
tensor of that size then starts on pages the kernel must map and zero on first write: one page
fault per 4 KiB. An update at the velocity size allocates dozens of 1.3 MB activations
(5 critics x 256 samples x 256 units), so a loop whose heap falls into that pattern pays about
250 faults per activation and roughly a third more time per update (measured on a 2-core AMD
EPYC, one thread: 4,442 faults and 69 ms per update, against 8 faults and 53 ms with the
thresholds below).

Whether a process falls into it depends on its allocation history, not on the update: the
trainer's update measured 0-4 faults per update, while the same update in a benchmark process
alone measured thousands, and fewer when another benchmark had run in that process first.
Fixing both thresholds (which also turns glibc's adaptation off) makes the cost the same in
every process.

The price is resident memory: freed blocks of up to ``mmap_threshold`` bytes stay in the heap
for reuse, and up to ``trim_threshold`` bytes of free heap are kept rather than returned.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

__all__ = ["retain_freed_memory"]

log = logging.getLogger(__name__)

# mallopt parameter numbers, from glibc's <malloc.h>.
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# glibc refuses an mmap threshold above HEAP_MAX_SIZE / 2: 32 MiB on 64-bit builds.
_MAX_MMAP_THRESHOLD = 32 * 1024 * 1024
_MAX_INT = 2**31 - 1  # mallopt takes a C int


def _glibc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018  glibc only (musl has no such symbol)
    except (OSError, AttributeError):
        return None
    return libc


def retain_freed_memory(
    trim_threshold: int = 1 << 30, mmap_threshold: int = _MAX_MMAP_THRESHOLD
) -> bool:
    """Set glibc's trim and mmap thresholds for this process (``mallopt``); ``True`` if set.

    Call it once, at the start of a script that owns the process (a training loop of your
    own, a benchmark): it changes how every later allocation of the process is served. On a
    system without glibc (macOS, Windows, musl) it does nothing and returns ``False``.

    Args:
        trim_threshold: bytes of free memory at the top of the heap kept before glibc returns
            any to the kernel; in ``[0, 2**31 - 1]``.
        mmap_threshold: blocks at least this large get their own ``mmap`` (and are returned
            when freed); in ``[0, 32 MiB]``. Keep it above the largest tensor the loop
            allocates per step.

    Returns:
        whether both thresholds were set.

    Examples:
        >>> import sys
        >>> retain_freed_memory() == sys.platform.startswith("linux")  # glibc on Linux
        True
    """
    if not 0 <= trim_threshold <= _MAX_INT:
        raise ValueError(
            f"trim_threshold must be in [0, {_MAX_INT}] bytes (a C int), got {trim_threshold!r}."
        )
    if not 0 <= mmap_threshold <= _MAX_MMAP_THRESHOLD:
        raise ValueError(
            f"mmap_threshold must be in [0, {_MAX_MMAP_THRESHOLD}] bytes (glibc's limit on "
            f"64-bit builds), got {mmap_threshold!r}."
        )
    libc = _glibc()
    if libc is None:
        log.debug("retain_freed_memory: no glibc on %s; allocator left as it is", sys.platform)
        return False
    ok = bool(libc.mallopt(_M_TRIM_THRESHOLD, int(trim_threshold))) and bool(
        libc.mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold))
    )
    if ok:
        log.debug("glibc malloc: trim threshold %d B, mmap threshold %d B", trim_threshold,
                  mmap_threshold)
    else:
        log.warning("glibc's mallopt refused the thresholds (trim %d B, mmap %d B)",
                    trim_threshold, mmap_threshold)
    return ok
