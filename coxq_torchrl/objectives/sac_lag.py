"""SACLagLoss: the SAC-Lag baseline, two point critics per signal and the Lagrangian actor."""

from __future__ import annotations

from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule

from coxq_torchrl.limits import rejects_cost_limit
from coxq_torchrl.objectives._tqc_cost_checks import SAC_POINT_CRITICS, reject_fixed
from coxq_torchrl.objectives.tqc_cost import TQCCostLoss

__all__ = ["SACLagLoss"]


class SACLagLoss(TQCCostLoss):
    """SAC-Lag: two point critics per signal, mean-squared TD error, the same Lagrangian actor.

    The baseline of docs/ALGORITHM.md ("Critics"), :class:`TQCCostLoss` configured by its
    constructor: each critic outputs one value (``num_quantiles=1``), the reward target is the
    minimum of the two target critics (clipped double-Q: ``reward_atoms_to_drop=1``, the top
    pooled atom), the cost target their maximum (``cost_atoms_to_drop=1``, pessimistic), the
    critics regress it with a squared error (``critic_loss_type="mse"``), and the actor uses
    the SAC minimum of the two reward critics (``actor_reward_reduction="min"``) plus the same
    rectified penalty on the (mean) cost critic. The per-term methods are
    :class:`TQCCostLoss`'s.

    Args:
        actor_network, qvalue_network, cost_qvalue_network: as :class:`TQCCostLoss`; the
            critics output a trailing dim of 1.

    Keyword Args:
        q_cost_limit: ``d`` on the Q scale. Other keyword arguments are those of
            :class:`TQCCostLoss` except the critic-shape ones, which are fixed.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
        >>> critic = lambda: make_quantile_critic(3, 2, 1, num_cells=[8])  # point critics
        >>> loss = SACLagLoss(actor, critic(), critic(), q_cost_limit=2.5)
        >>> loss.num_qvalue_nets, loss.num_quantiles, loss.critic_loss_type
        (2, 1, 'mse')
    """

    _FIXED = (*SAC_POINT_CRITICS, "num_cost_qvalue_nets", "cost_atoms_to_drop", "kappa")

    @rejects_cost_limit("q_cost_limit")
    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        q_cost_limit: float,
        **kwargs,
    ) -> None:
        reject_fixed("SACLagLoss", self._FIXED, kwargs, "two point critics per signal")
        super().__init__(
            actor_network,
            qvalue_network,
            cost_qvalue_network,
            q_cost_limit=q_cost_limit,
            **SAC_POINT_CRITICS,
            cost_atoms_to_drop=1,  # max of the two target cost critics (pessimistic)
            **kwargs,
        )
