"""What the COX exploration module reads from the object that owns the critics."""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

from tensordict import TensorDictBase
from torch import Tensor

__all__ = ["ExplorationCritics"]


@runtime_checkable
class ExplorationCritics(Protocol):
    """The critic interface of :class:`~coxq_torchrl.modules.COXExplorationModule`.

    :class:`~coxq_torchrl.objectives.TQCCostLoss` (and its subclasses) implement it; so can any
    object that owns a reward and a cost quantile-critic ensemble and a Lagrange multiplier.
    The module reads these members at every step (never copies), so it always sees the
    current critics and λ.

    Attributes:
        cvar_fraction: upper fraction of cost quantile slots in ``Q_c^CVaR``, in ``(0, 1]``.
        penalty_coef: the rectifier coefficient ``c`` the module defaults to.
        num_quantiles: quantiles per critic (``M``).
        num_qvalue_nets: critics per signal (``N``); ``bounds_std="sample"`` needs two.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
        >>> from coxq_torchrl.objectives import TQCCostLoss
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
        >>> critic = lambda: make_quantile_critic(3, 2, 4, num_cells=[8])
        >>> loss = TQCCostLoss(actor, critic(), critic(), cost_limit=1.0, num_qvalue_nets=2,
        ...                    num_quantiles=4, top_quantiles_to_drop_per_net=1,
        ...                    bottom_cost_quantiles_to_drop_per_net=1)
        >>> isinstance(loss, ExplorationCritics), isinstance(object(), ExplorationCritics)
        (True, False)
    """

    cvar_fraction: float
    penalty_coef: float
    num_quantiles: int
    num_qvalue_nets: int

    @property
    def multiplier(self) -> Tensor:
        """The current Lagrange multiplier λ, a detached 0-dim tensor."""
        ...

    @property
    def cost_limit(self) -> Tensor:
        """``d``, the cost limit on the Q scale (0-dim)."""
        ...

    def critic_quantiles(
        self,
        tensordict: TensorDictBase,
        action: Tensor | None = None,
        *,
        signal: Literal["reward", "cost"],
    ) -> Tensor:
        """Quantiles ``(N, *B, M)`` of the ``signal`` ensemble at ``action``.

        ``tensordict`` (batch ``B``) holds the critics' non-action inputs; the result must be
        differentiable w.r.t. ``action`` (the module differentiates it with autograd).
        """
        ...
