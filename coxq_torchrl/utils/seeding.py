"""One seeding helper for Python, NumPy, torch and an env, used by scripts and tests alike."""

from __future__ import annotations

import random

import numpy as np
import torch
from torchrl.envs import EnvBase

__all__ = ["seed_everything"]

_MAX_SEED = 2**32 - 1  # NumPy's legacy global RNG accepts at most 32-bit seeds


def seed_everything(seed: int, env: EnvBase | None = None) -> int:
    """Seed Python's ``random``, NumPy's global RNG, torch (CPU and CUDA) and optionally an env.

    A batched TorchRL env derives distinct seeds for its copies from ``seed``.

    Args:
        seed: an integer in ``[0, 2**32 - 1]``.
        env: a TorchRL env to seed with ``env.set_seed(seed)``.

    Returns:
        the seed, for logging.

    Examples:
        >>> import torch
        >>> _ = seed_everything(3); a = torch.rand(2)
        >>> _ = seed_everything(3); b = torch.rand(2)
        >>> bool((a == b).all())
        True
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer in [0, {_MAX_SEED}], got {seed!r}.")
    seed = int(seed)
    if not 0 <= seed <= _MAX_SEED:
        raise ValueError(f"seed must be an integer in [0, {_MAX_SEED}], got {seed}.")
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device
    if env is not None:
        env.set_seed(seed)
    return seed
