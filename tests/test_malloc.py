"""retain_freed_memory: the argument checks, and that fresh large blocks stop page-faulting."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from coxq_torchrl.utils import retain_freed_memory
from coxq_torchrl.utils.malloc import _glibc

glibc_only = pytest.mark.skipif(_glibc() is None, reason="needs glibc (Linux)")

# An update's pattern in miniature: BLOCKS activations of 1.3 MB (5 critics x 256 x 256
# float32) alive together, written, then all freed; repeated. Prints page faults per round.
# With glibc's defaults the first free lifts the mmap threshold to one block and the trim
# threshold to two, so freeing all of them leaves more than that at the heap's top, glibc
# returns it, and the next round faults on every page again.
_PROBE = textwrap.dedent(
    """
    import ctypes, resource, sys
    from coxq_torchrl.utils import retain_freed_memory
    if sys.argv[1] == "retain":
        assert retain_freed_memory()
    libc = ctypes.CDLL("libc.so.6")
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc.argtypes = [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    size, blocks = 5 * 256 * 256 * 4, int(sys.argv[2])
    def one_round():
        ptrs = [libc.malloc(size) for _ in range(blocks)]
        for p in ptrs:
            ctypes.memset(p, 1, size)
        for p in ptrs:
            libc.free(p)
    one_round()  # the first round maps its pages in any case
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        one_round()
    print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start) / 20)
    """
)
_BLOCKS = 8
_PAGES_PER_ROUND = _BLOCKS * 5 * 256 * 256 * 4 // 4096


def _faults_per_round(mode: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, mode, str(_BLOCKS)],
        capture_output=True, text=True, check=True,
    )
    return float(out.stdout.strip())


@glibc_only
def test_fixed_thresholds_stop_page_faults_on_reused_activations():
    retained = _faults_per_round("retain")
    default = _faults_per_round("default")
    assert retained < 0.01 * _PAGES_PER_ROUND, (retained, _PAGES_PER_ROUND)
    # The behaviour the utility exists for: glibc's adaptive policy maps most pages again.
    assert default > 0.5 * _PAGES_PER_ROUND, (default, _PAGES_PER_ROUND)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"trim_threshold": -1}, r"trim_threshold must be in \[0, 2147483647\] bytes .* got -1"),
        ({"trim_threshold": 2**31}, r"trim_threshold must be in .* got 2147483648"),
        ({"mmap_threshold": 2**26}, r"mmap_threshold must be in \[0, 33554432\] .* got 67108864"),
        ({"mmap_threshold": -5}, r"mmap_threshold must be in .* got -5"),
    ],
)
def test_rejects_thresholds_glibc_cannot_take(kwargs, message):
    with pytest.raises(ValueError, match=message):
        retain_freed_memory(**kwargs)


def test_without_glibc_it_changes_nothing(monkeypatch):
    import coxq_torchrl.utils.malloc as malloc

    monkeypatch.setattr(malloc, "_glibc", lambda: None)
    assert retain_freed_memory() is False
