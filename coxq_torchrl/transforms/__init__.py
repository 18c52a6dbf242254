"""Transforms: the canonical cost entry, episode sums, the exploration budget and the collection
budget's ledger."""

from coxq_torchrl.transforms.budget_ledger import CollectionBudgetLedger
from coxq_torchrl.transforms.cost_budget import CostRecentBudget
from coxq_torchrl.transforms.cost_signal import (
    CostSignal,
    NonFiniteSignalError,
    missing_cost_error,
)
from coxq_torchrl.transforms.delta_adaptation import FrozenBudgetWarning
from coxq_torchrl.transforms.episode_sum import EpisodeSum

__all__ = [
    "CollectionBudgetLedger",
    "CostRecentBudget",
    "CostSignal",
    "EpisodeSum",
    "FrozenBudgetWarning",
    "NonFiniteSignalError",
    "missing_cost_error",
]
