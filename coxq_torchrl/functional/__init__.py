"""The math that losses and exploration share, in plain torch: the lowest layer.

* :mod:`~coxq_torchrl.functional.bounds`: the values read off the critic ensembles
  (``Q_r^mean``, ``Q_r^UB``, ``Q_c^CVaR``, ``Q_c^LB``, ``Q_c^mean``) and their closed-form
  gradients w.r.t. the quantiles.
* :mod:`~coxq_torchrl.functional.quantile`: quantile fractions, TQC's pooled truncated targets
  and the quantile Huber loss (the pairwise definition).
* :mod:`~coxq_torchrl.functional.geometry`: the Σ-metric of the exploration shift (inner
  product, norm, cone projection / Policy-MGDA, Lemma 2's step).

Nothing here imports another part of the package; :mod:`coxq_torchrl.kernels` (fast
equivalents), :mod:`coxq_torchrl.modules` and :mod:`coxq_torchrl.objectives` build on it.
"""

from coxq_torchrl.functional.bounds import (
    bound_cotangents,
    cost_cvar,
    cost_lower_bound,
    cost_lower_bound_grad,
    cost_mean,
    cost_mean_grad,
    cost_tail_mean,
    cvar_tail_size,
    episodic_to_q_limit,
    reward_mean,
    reward_upper_bound,
    reward_upper_bound_grad,
)
from coxq_torchrl.functional.geometry import (
    adaptive_step,
    lemma2_step_and_norm,
    policy_mgda,
    project_to_cone,
    shift_loc,
    sigma_inner,
    sigma_norm,
)
from coxq_torchrl.functional.quantile import (
    quantile_huber_loss_pairwise,
    quantile_midpoints,
    truncated_pooled_atoms,
)

__all__ = [
    "adaptive_step",
    "bound_cotangents",
    "cost_cvar",
    "cost_lower_bound",
    "cost_lower_bound_grad",
    "cost_mean",
    "cost_mean_grad",
    "cost_tail_mean",
    "cvar_tail_size",
    "episodic_to_q_limit",
    "lemma2_step_and_norm",
    "policy_mgda",
    "project_to_cone",
    "quantile_huber_loss_pairwise",
    "quantile_midpoints",
    "reward_mean",
    "reward_upper_bound",
    "reward_upper_bound_grad",
    "shift_loc",
    "sigma_inner",
    "sigma_norm",
    "truncated_pooled_atoms",
]
