"""Losses (TQCCostLoss, SACLagLoss, CALLoss, PPOLagLoss), their multipliers and the realised-cost
floor on λ (CollectionCostFloor), on the math of
:mod:`coxq_torchrl.functional` and the fast paths of :mod:`coxq_torchrl.kernels`, whose public
functions are exported here too (docs/ALGORITHM.md)."""

from coxq_torchrl.functional.bounds import (
    cost_cvar,
    cost_lower_bound,
    cost_mean,
    cost_tail_mean,
    cvar_tail_size,
    episodic_to_q_limit,
    reward_mean,
    reward_upper_bound,
)
from coxq_torchrl.functional.quantile import quantile_huber_loss_pairwise, quantile_midpoints
from coxq_torchrl.kernels.quantile import quantile_huber_loss, truncated_pooled_atoms
from coxq_torchrl.objectives.cal import CALLoss, cost_upper_bound
from coxq_torchrl.objectives.collection_cost_floor import CollectionCostFloor
from coxq_torchrl.objectives.multiplier import LagrangeMultiplier
from coxq_torchrl.objectives.pid_lagrangian import PIDLagrangian
from coxq_torchrl.objectives.sac_lag import SACLagLoss
from coxq_torchrl.objectives.tqc_cost import TQCCostLoss

__all__ = [
    "CALLoss",
    "CollectionCostFloor",
    "LagrangeMultiplier",
    "PIDLagrangian",
    "SACLagLoss",
    "TQCCostLoss",
    "cost_cvar",
    "cost_lower_bound",
    "cost_mean",
    "cost_tail_mean",
    "cost_upper_bound",
    "cvar_tail_size",
    "episodic_to_q_limit",
    "quantile_huber_loss",
    "quantile_huber_loss_pairwise",
    "quantile_midpoints",
    "reward_mean",
    "reward_upper_bound",
    "truncated_pooled_atoms",
]
