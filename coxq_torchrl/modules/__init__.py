"""Policy and critic modules: network factories, the COX exploration module, Σ-geometry."""

from coxq_torchrl.modules.critic_source import ExplorationCritics
from coxq_torchrl.modules.cudagraph import CudaGraphPolicy, cudagraph_policy
from coxq_torchrl.modules.exploration import COXExplorationModule
from coxq_torchrl.modules.geometry import (
    adaptive_step,
    policy_mgda,
    shift_loc,
    sigma_inner,
    sigma_norm,
)
from coxq_torchrl.modules.networks import make_quantile_critic, make_tanh_normal_actor

__all__ = [
    "COXExplorationModule",
    "CudaGraphPolicy",
    "ExplorationCritics",
    "adaptive_step",
    "cudagraph_policy",
    "make_quantile_critic",
    "make_tanh_normal_actor",
    "policy_mgda",
    "shift_loc",
    "sigma_inner",
    "sigma_norm",
]
