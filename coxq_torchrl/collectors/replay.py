"""``make_replay_buffer``: a TorchRL replay buffer that stores only what the loss reads."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform

from coxq_torchrl.collectors.cost_sampler import CostPrioritizedSampler
from coxq_torchrl.transforms.observation_norm import (
    RenormalizeObservation,
    find_observation_norm,
    stored_keys,
)

__all__ = ["StoreKeys", "make_replay_buffer"]


class StoreKeys(Transform):
    """Write-time replay transform: keep ``keys`` of a batch and flatten it to one dimension.

    Appended with ``invert=True`` (see :func:`make_replay_buffer`), it runs on ``extend``: a
    collector batch of any shape (``[envs, time]``, ``[workers, envs, time]``) is stored as
    transitions, without the exploration diagnostics, the shifted distribution or anything
    else the loss never reads. A missing key is a ``KeyError`` naming it.

    Args:
        keys: the entries to store (e.g. ``loss.in_keys``).
    """

    def __init__(self, keys: Sequence[NestedKey]) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.keys = [unravel_key(k) for k in keys]

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        present = set(tensordict.keys(True))
        missing = [k for k in self.keys if k not in present]
        if missing:
            raise KeyError(
                f"the batch to store lacks {missing} (the loss reads them); its entries: "
                f"{sorted(tensordict.keys(True, True), key=str)}."
            )
        return tensordict.select(*self.keys).reshape(-1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(keys={self.keys})"


def make_replay_buffer(
    size: int,
    batch_size: int,
    *,
    keys: Sequence[NestedKey],
    memmap_dir: str | Path | None = None,
    env: EnvBase | None = None,
    device: torch.device | str = "cpu",
    cost_priority: float = 1.0,
    cost_key: NestedKey = ("next", "cost"),
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` of ``size`` transitions holding only ``keys``.

    ``replay.extend(batch)`` takes a collector batch as it comes (any batch shape) and stores
    the ``keys`` of each transition (:class:`StoreKeys`); ``replay.sample()`` returns
    ``batch_size`` of them. Pass ``keys=loss.in_keys``.

    With ``env`` a training env that normalises observations
    (:func:`~coxq_torchrl.transforms.observation_norm.add_observation_norm`), the raw
    observations are stored instead of the normalised ones, and every sample is renormalised
    with the env's statistics of that moment
    (:class:`~coxq_torchrl.transforms.observation_norm.RenormalizeObservation`), as the
    collection policy sees them.

    Args:
        size: capacity in transitions, ``>= 1``.
        batch_size: transitions per ``sample()``, in ``[1, size]``.
        keys: the entries to store (the loss's ``in_keys``), not empty.
        memmap_dir: keep the storage in memory-mapped files in this directory
            (``LazyMemmapStorage``); ``None``: in memory (``LazyTensorStorage``).
        env: the training env, to follow its observation normalisation (``None``: none).
        device: where an in-memory storage lives; on a GPU, sampling then needs no
            host-to-device copy (memory-mapped storage stays on the CPU).
        cost_priority: ``1`` (default): uniform sampling (TorchRL's ``RandomSampler``); else
            a transition whose ``cost_key`` entry is positive is drawn this many times as
            often as one without (:class:`~coxq_torchrl.collectors.CostPrioritizedSampler`).
        cost_key: the stored cost entry ``cost_priority`` reads (one of ``keys``).

    Raises:
        ValueError: ``size``, ``batch_size``, ``keys`` or ``cost_priority`` out of range, or
            ``cost_priority != 1`` with ``cost_key`` not among ``keys``.

    Examples:
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("ToyHazard-v0", num_envs=2, seed=0)
        >>> replay = make_replay_buffer(100, 4, keys=["observation", "action", ("next", "cost")])
        >>> _ = replay.extend(env.rollout(5))
        >>> len(replay), sorted(replay.sample().keys(True, True), key=str)
        (10, [('next', 'cost'), 'action', 'index', 'observation'])
    """
    for name, value in (("size", size), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}.")
    if batch_size > size:
        raise ValueError(f"batch_size={batch_size} exceeds the buffer size={size}.")
    keys = list(keys)
    if not keys:
        raise ValueError("keys must name at least one entry (pass loss.in_keys), got [].")
    sampler = CostPrioritizedSampler(cost_priority, cost_key)  # validates cost_priority
    if sampler.priority == 1.0:
        sampler = None  # uniform: TensorDictReplayBuffer's default, RandomSampler
    elif sampler.cost_key not in [unravel_key(k) for k in keys]:
        raise ValueError(
            f"cost_priority={cost_priority} reads the stored {sampler.cost_key}, which is "
            f"not among keys={keys}; add it or use cost_priority=1."
        )
    storage = (
        LazyTensorStorage(size, device=torch.device(device))
        if memmap_dir is None
        else LazyMemmapStorage(size, scratch_dir=Path(memmap_dir))
    )
    norm = find_observation_norm(env)
    replay = TensorDictReplayBuffer(
        storage=storage,
        batch_size=batch_size,
        sampler=sampler,
        transform=None if norm is None else RenormalizeObservation(norm),
    )
    replay.append_transform(
        StoreKeys(keys if env is None else stored_keys(keys, env)), invert=True
    )
    return replay
