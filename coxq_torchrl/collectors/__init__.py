"""Collectors and replay: the factories the trainer and users share.

:func:`make_collector` builds TorchRL's ``Collector`` (one process) or ``MultiSyncCollector``
(atomic weight sync, one δ adapted in the main process for every worker);
:func:`make_replay_buffer` a ``TensorDictReplayBuffer`` that stores only what the loss reads,
sampled uniformly or, with :class:`CostPrioritizedSampler`, with costly transitions oversampled.
"""

from coxq_torchrl.collectors.collector import BudgetFromBatches, SyncedDelta, make_collector
from coxq_torchrl.collectors.cost_sampler import CostPrioritizedSampler
from coxq_torchrl.collectors.replay import StoreKeys, make_replay_buffer

__all__ = [
    "BudgetFromBatches",
    "CostPrioritizedSampler",
    "StoreKeys",
    "SyncedDelta",
    "make_collector",
    "make_replay_buffer",
]
