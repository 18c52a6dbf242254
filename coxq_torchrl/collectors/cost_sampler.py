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

from coxq_torchrl._compat import sampler_generator, storage_tensordict

__all__ = ["CostPrioritizedSampler"]


class CostPrioritizedSampler(Sampler):
    """Sample with replacement, a transition with ``cost > 0`` ``priority`` times as likely.

    With ``n`` stored transitions of which ``m`` have a positive cost, each draw is a costly
    transition with probability ``priority·m / (priority·m + n − m)`` and, within each kind,
    uniform. The draws are exact rejection sampling from uniform candidates, reading only the
    candidates' costs: a batch of ``B`` costs about ``B·max(priority, 1/priority)`` candidate
    reads whatever ``n`` is. They use the buffer's generator when it has one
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
        cost = data.get(self.cost_key, None)
        if cost is None:
            raise KeyError(
                f"CostPrioritizedSampler reads {self.cost_key} of the stored transitions; the "
                f"storage holds {sorted(data.keys(True, True), key=str)}."
            )
        # Rejection sampling: a uniform candidate is kept with probability w_i / max(w), so the
        # kept ones are i.i.d. with P(i) ∝ w_i, and only the candidates' costs are read (no
        # pass over the buffer). At least min(w, 1/w) of the candidates are kept.
        w = self.priority
        keep_costly, keep_free = w / max(w, 1.0), 1.0 / max(w, 1.0)
        chunk = math.ceil(1.25 * batch_size * max(w, 1.0 / w)) + 16
        kept, have = [], 0
        generator = sampler_generator(self)
        while have < batch_size:
            index = torch.randint(n, (chunk,), generator=generator, device=cost.device)
            costly = (cost[index].reshape(chunk, -1) > 0).any(-1)
            threshold = torch.where(costly, keep_costly, keep_free)
            uniform = torch.rand(chunk, generator=generator, device=cost.device)
            kept.append(index[uniform < threshold])
            have += kept[-1].numel()
        return torch.cat(kept)[:batch_size], {}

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
