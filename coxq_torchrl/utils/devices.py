"""What the machine can run: native bf16 matrix products, CUDA graphs.

The checks of ``optim.precision`` and ``optim.cudagraphs`` live here, below both the config
validation (which refuses a setting before anything is built) and the update step (which
refuses it again when called directly).
"""

from __future__ import annotations

import functools
from pathlib import Path

import torch

__all__ = ["PRECISIONS", "bf16_support", "check_update_options"]

PRECISIONS = ("fp32", "bf16")
_CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@functools.lru_cache(maxsize=1)
def _cpu_flags() -> frozenset[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def bf16_support(device: torch.device | str) -> tuple[bool, str]:
    """Whether ``device`` multiplies bf16 matrices natively, and what was found.

    CUDA: ``torch.cuda.is_bf16_supported()``. CPU: the ``amx_bf16`` or ``avx512_bf16`` flag in
    ``/proc/cpuinfo`` (PyTorch's oneDNN kernels use them); without them bf16 is emulated and
    slower than float32.

    Examples:
        >>> ok, why = bf16_support("cpu")
        >>> isinstance(ok, bool) and "cpu" in why.lower()
        True
    """
    device = torch.device(device)
    if device.type == "cuda":
        ok = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return ok, f"CUDA bf16 supported: {ok}"
    if device.type == "cpu":
        found = sorted(f for f in _CPU_BF16_FLAGS if f in _cpu_flags())
        capability = torch.backends.cpu.get_cpu_capability()
        why = (
            f"CPU capability {capability}, bf16 flags "
            f"{', '.join(found) if found else 'none'} (looked for {', '.join(_CPU_BF16_FLAGS)})"
        )
        return bool(found), why
    return False, f"device type {device.type!r} is not supported for bf16 here"


def check_update_options(precision: str, cudagraphs: bool, device: torch.device | str) -> None:
    """Refuse ``optim.precision`` / ``optim.cudagraphs`` settings the device cannot run.

    Raises:
        ValueError: an unknown precision; bf16 on a device without bf16 matrix units;
            ``cudagraphs=True`` on a device that is not CUDA.

    Examples:
        >>> check_update_options("fp32", False, "cpu")
        >>> try:
        ...     check_update_options("fp32", True, "cpu")
        ... except ValueError as err:
        ...     print(str(err).split(":")[0])
        optim.cudagraphs=true needs device=cuda
    """
    device = torch.device(device)
    if precision not in PRECISIONS:
        raise ValueError(f"optim.precision must be one of {PRECISIONS}, got {precision!r}.")
    if precision == "bf16":
        ok, why = bf16_support(device)
        if not ok:
            raise ValueError(
                f"optim.precision=bf16 on device={str(device)!r}, which has no native bf16 "
                f"matrix units ({why}): bf16 would be emulated and slower than fp32; use "
                f"optim.precision=fp32."
            )
    if cudagraphs and device.type != "cuda":
        raise ValueError(
            f"optim.cudagraphs=true needs device=cuda: CUDA graphs capture GPU kernels; got "
            f"device={str(device)!r}. Use optim.cudagraphs=false on this device."
        )
