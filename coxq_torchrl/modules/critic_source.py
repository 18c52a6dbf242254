"""What the COX exploration module reads from the object that owns the critics."""

from __future__ import annotations

from typing import Literal, NamedTuple, Protocol, runtime_checkable

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor

__all__ = ["CriticEnsemble", "ExplorationCriticEnsembles", "ExplorationCritics"]


@runtime_checkable
class ExplorationCritics(Protocol):
    """The critic interface of :class:`~coxq_torchrl.modules.COXExplorationModule`.

    ``TQCCostLoss`` (and its subclasses) implement it; so can any object that owns a reward and
    a cost quantile-critic ensemble and a Lagrange multiplier. The module reads these members
    at every step (never copies), so it always sees the current critics and λ. An object that
    also has the :class:`ExplorationCriticEnsembles` method lets the module compute the
    bounds' gradients without autograd.

    Attributes:
        cvar_fraction: upper fraction of cost quantile slots in ``Q_c^CVaR``, in ``(0, 1]``.
        penalty_coef: the rectifier coefficient ``c`` the module defaults to.
        num_quantiles: quantiles per critic (``M``).
        num_qvalue_nets: critics per signal (``N``); ``bounds_std="sample"`` needs two.

    Examples:
        >>> import torch
        >>> class ConstantCritics:  # reward Q = 1, cost Q = 0 for every critic and slot
        ...     cvar_fraction, penalty_coef, num_quantiles, num_qvalue_nets = 0.5, 10.0, 4, 2
        ...     multiplier, q_cost_limit = torch.tensor(1.0), torch.tensor(0.5)
        ...     def critic_quantiles(self, tensordict, action=None, *, signal):
        ...         value = 1.0 if signal == "reward" else 0.0
        ...         return action.new_full((2, *action.shape[:-1], 4), value) + 0 * action[..., :1]
        >>> isinstance(ConstantCritics(), ExplorationCritics)
        True
        >>> isinstance(object(), ExplorationCritics)
        False
        >>> isinstance(ConstantCritics(), ExplorationCriticEnsembles)  # autograd, then
        False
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
    def q_cost_limit(self) -> Tensor:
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


class CriticEnsemble(NamedTuple):
    """One critic ensemble as its owner evaluates it: a module and the stacked parameters.

    Attributes:
        network: one critic, the architecture of all ``N`` (its own parameters are not read).
        params: the ``N`` critics' live parameters, stacked (leading dim ``N``), as
            ``params[n].to_module(network)`` would run critic ``n``. Read at every call, so
            optimiser steps and ``load_state_dict`` are seen.
        action_key: the critic's action input.
    """

    network: TensorDictModule
    params: TensorDictBase
    action_key: NestedKey


@runtime_checkable
class ExplorationCriticEnsembles(ExplorationCritics, Protocol):
    """:class:`ExplorationCritics` whose ensembles are open to the module's hand-written VJP.

    With critics that are ReLU MLPs over the concatenated inputs (what
    :func:`~coxq_torchrl.modules.make_quantile_critic` builds), the module pulls the bounds'
    gradients back through the stacked parameters by hand
    (:class:`~coxq_torchrl.kernels.EnsembleVJP`) instead of autograd through
    :meth:`critic_quantiles`; the two agree to rounding. The hand path must reproduce
    :meth:`critic_quantiles`' forward pass, so an owner returns ``None`` where it evaluates
    its critics some other way.
    """

    def critic_ensembles(self) -> tuple[CriticEnsemble, CriticEnsemble] | None:
        """``(reward, cost)`` ensembles as :meth:`critic_quantiles` evaluates them (with the
        live parameters), or ``None``: then the module differentiates by autograd."""
        ...
