"""Policy and critic modules: network factories, the COX exploration module and the critic
interface it reads. The Σ-geometry it uses is :mod:`coxq_torchrl.functional.geometry`, exported
here too."""

from coxq_torchrl.functional.geometry import (
    adaptive_step,
    policy_mgda,
    project_to_cone,
    shift_loc,
    sigma_inner,
    sigma_norm,
)
from coxq_torchrl.modules.budget_shield import EpisodeBudgetShield
from coxq_torchrl.modules.critic_source import (
    CriticEnsemble,
    ExplorationCriticEnsembles,
    ExplorationCritics,
)
from coxq_torchrl.modules.cudagraph import CudaGraphPolicy, cudagraph_policy
from coxq_torchrl.modules.exploration import COXExplorationModule
from coxq_torchrl.modules.networks import make_quantile_critic, make_tanh_normal_actor

__all__ = [
    "COXExplorationModule",
    "CriticEnsemble",
    "CudaGraphPolicy",
    "EpisodeBudgetShield",
    "ExplorationCriticEnsembles",
    "ExplorationCritics",
    "adaptive_step",
    "cudagraph_policy",
    "make_quantile_critic",
    "make_tanh_normal_actor",
    "policy_mgda",
    "project_to_cone",
    "shift_loc",
    "sigma_inner",
    "sigma_norm",
]
