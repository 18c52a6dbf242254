"""``CostPrioritizedSampler``: replay that draws transitions with a cost more often.

The paper suggests prioritised replay of cost transitions for a cost critic that learns too
slowly where costs are rare. TorchRL's ``PrioritizedSampler`` needs its C++ segment tree, which
is not available with every torch build, and it prioritises by TD error; this sampler is the
simpler, fixed rule: a stored transition whose cost is positive is drawn ``priority`` times as
often as one without, every draw independent (with replacement, like ``RandomSampler``).

There is no importance-sampling correction: every loss term (reward critic, cost critic,
actor, multiplier) sees the reweighted distribution, so the cost critic's estimate leans
towards the costly transitions. That lean is the point of the remedy (docs/ALGORITHM.md,
"Options beyond the paper"); ``priority = 1`` is uniform replay and the trainer then uses
TorchRL's ``RandomSampler`` instead.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict.utils import NestedKey, unravel_key
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from coxq_torchrl._compat import storage_tensordict

__all__ = ["CostPrioritizedSampler"]


class CostPrioritizedSampler(Sampler):
    """Sample with replacement, a transition with ``cost > 0`` ``priority`` times as likely.

    With ``n`` stored transitions of which ``m`` have a positive cost, each draw is a costly
    transition with probability ``priority·m / (priority·m + n − m)`` and, within each kind,
    uniform. Each ``sample`` reads the stored cost column once (``O(n)``: about 0.1 ms at
    ``n = 20k``, a few ms at ``n = 1M``). The draws use the buffer's generator when it has one
    (``ReplayBuffer(generator=...)``), else torch's global one, so seeded runs repeat.

    Args:
        priority: the weight of a costly transition relative to a cost-free one, a finite
            number ``> 0`` (``1``: uniform; ``> 1``: costly transitions oversampled).
        cost_key: where the stored transitions keep their cost (default ``("next", "cost")``).

    Raises:
        ValueError: ``priority`` not a finite number ``> 0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> replay = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=1000,
        ...                                 sampler=CostPrioritizedSampler(9.0))
        >>> cost = torch.zeros(100, 1)
        >>> cost[:10] = 1.0  # 10 % of the transitions have a cost
        >>> _ = replay.extend(TensorDict({("next", "cost"): cost}, batch_size=[100]))
        >>> _ = torch.manual_seed(0)
        >>> frac = (replay.sample()["next", "cost"] > 0).float().mean().item()
        >>> round(frac, 1)  # 9·10 / (9·10 + 90) = 0.5
        0.5
    """

    requires_shared_state = False

    def __init__(self, priority: float, cost_key: NestedKey = ("next", "cost")) -> None:
        if (isinstance(priority, bool) or not isinstance(priority, (int, float))
                or not math.isfinite(priority) or priority <= 0):
            raise ValueError(
                f"priority must be a finite number > 0 (1 = uniform replay), got {priority!r}."
            )
        self.priority = float(priority)
        self.cost_key = unravel_key(cost_key)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("CostPrioritizedSampler: cannot sample from an empty buffer.")
        data = storage_tensordict(storage)
        if self.cost_key not in data.keys(True):
            raise KeyError(
                f"CostPrioritizedSampler reads {self.cost_key} of the stored transitions; the "
                f"storage holds {sorted(data.keys(True, True), key=str)}."
            )
        cost = data.get(self.cost_key)[:n].reshape(n, -1)
        costly = (cost > 0).any(-1)
        # w_i = 1 + (priority - 1)·1[c_i > 0]: multinomial normalises the weights.
        weights = costly.to(torch.float64).mul_(self.priority - 1.0).add_(1.0)
        index = torch.multinomial(weights, batch_size, replacement=True, generator=self._rng)
        return index.to(cost.device), {}

    def _empty(self) -> None:
        pass

    def dumps(self, path) -> None:
        # Stateless: the weights are re-read from the storage at each draw.
        pass

    def loads(self, path) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return

    def __repr__(self) -> str:
        return f"{type(self).__name__}(priority={self.priority}, cost_key={self.cost_key})"
