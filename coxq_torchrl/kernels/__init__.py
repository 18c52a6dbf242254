"""Hand-written fast paths, each equal to a plain-torch definition in :mod:`coxq_torchrl.functional`
or to autograd through the critics.

* :func:`stacked_relu_mlp` (:mod:`~coxq_torchrl.kernels.fused_mlp`): an ensemble of ReLU MLPs
  as one autograd node with a hand-written backward;
  :func:`stacked_mlp_plan` (:mod:`~coxq_torchrl.kernels.stacked_mlp`) runs a critic ensemble
  as batched matrix products instead of TorchRL's ``vmap``.
* :func:`quantile_huber_loss` (:mod:`~coxq_torchrl.kernels.quantile`): the quantile Huber
  loss in closed form with its gradient; :func:`truncated_pooled_atoms` with NumPy's sort
  (:mod:`~coxq_torchrl.kernels.sort`).
* :class:`EnsembleVJP` (:mod:`~coxq_torchrl.kernels.ensemble_vjp`): the action gradient of a
  ReLU-MLP ensemble without autograd, for the exploration shift.

One switch (:mod:`~coxq_torchrl.kernels.switch`) selects them or their plain-autograd
references for every loss and exploration module: :func:`set_enabled`, the context manager
:func:`use_kernels`, or the environment variable ``COXQ_TORCHRL_KERNELS=0``; on by default.

Examples:
    >>> import torch
    >>> from coxq_torchrl import kernels
    >>> pred, target = torch.tensor([[[0.0, 1.0]]]), torch.tensor([[0.5]])
    >>> fast = kernels.quantile_huber_loss(pred, target)  # the closed form
    >>> with kernels.use_kernels(False):  # the pairwise definition
    ...     reference = kernels.quantile_huber_loss(pred, target)
    >>> torch.allclose(fast, reference)
    True
"""

from coxq_torchrl.kernels._numpy_sort import numpy_sort_last
from coxq_torchrl.kernels.ensemble_vjp import EnsembleVJP
from coxq_torchrl.kernels.fused_mlp import stacked_relu_mlp
from coxq_torchrl.kernels.quantile import (
    quantile_huber_loss,
    quantile_huber_loss_closed_form,
    truncated_pooled_atoms,
)
from coxq_torchrl.kernels.sort import argsort_rows, sorted_last
from coxq_torchrl.kernels.stacked_mlp import StackedMLPPlan, stacked_mlp_plan
from coxq_torchrl.kernels.switch import ENV_VAR, enabled, set_enabled, use_kernels

__all__ = [
    "ENV_VAR",
    "EnsembleVJP",
    "StackedMLPPlan",
    "argsort_rows",
    "enabled",
    "numpy_sort_last",
    "quantile_huber_loss",
    "quantile_huber_loss_closed_form",
    "set_enabled",
    "sorted_last",
    "stacked_mlp_plan",
    "stacked_relu_mlp",
    "truncated_pooled_atoms",
    "use_kernels",
]
