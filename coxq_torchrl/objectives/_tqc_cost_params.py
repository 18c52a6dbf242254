"""The trainable parameters of :class:`~coxq_torchrl.objectives.TQCCostLoss` and its state.

The multiplier and the cost limit as the loss exposes them, the optimiser groups, and the
``state_dict`` hook that reads checkpoints written before the multiplier was its own module.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["CostLossParameters"]


class CostLossParameters:
    """Mixin of a loss holding ``loss.lagrange`` and a ``_cost_limit`` buffer next to SAC's."""

    @property
    def cost_limit(self) -> Tensor:
        """``d``, the cost limit on the Q scale (a 0-dim buffer)."""
        return self._cost_limit

    @property
    def multiplier(self) -> Tensor:
        """The current Lagrange multiplier λ (detached, 0-dim; see :attr:`lagrange`)."""
        return self.lagrange.value

    def project_multiplier_(self) -> None:
        """Clamp a linear λ onto ``[0, lambda_max]`` in place (log form: ``m >= log_lambda_min``).

        Call it after the multiplier's optimiser step; reading :attr:`multiplier` also does.
        """
        self.lagrange.project_()

    def param_groups(
        self,
        *,
        lr_actor: float,
        lr_critic: float,
        lr_alpha: float,
        lr_lambda: float,
        lr_cost_critic: float | None = None,
    ) -> list[dict]:
        """Optimiser parameter groups, one per learning rate, each named.

        ``[{"name": "actor", ...}, {"name": "critic", ...}, {"name": "lambda", ...},
        {"name": "alpha", ...}]``, each with ``"params"`` and ``"lr"``: the actor, the reward and
        cost critics together, the multiplier's parameter and ``log α`` (absent with
        ``fixed_alpha=True``). Target ensembles are not trained, so they are in no group. Pass
        them all to one optimiser (``torch.optim.Adam(groups)``) or one each.

        With ``lr_cost_critic`` set, the cost critics leave ``"critic"`` for a group of their
        own, ``{"name": "cost_critic", ...}``, placed right after it: a cost critic that learns
        faster than the reward critic is one remedy for a cost estimate that lags behind the
        realised cost early in training (docs/ALGORITHM.md, "Options beyond the paper").

        Examples:
            >>> import torch
            >>> from torchrl.data import Bounded
            >>> from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
            >>> from coxq_torchrl.objectives import TQCCostLoss
            >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
            >>> loss = TQCCostLoss(actor, make_quantile_critic(3, 2, 4, num_cells=[8]),
            ...                    make_quantile_critic(3, 2, 4, num_cells=[8]), cost_limit=1.0,
            ...                    num_qvalue_nets=2, num_quantiles=4,
            ...                    top_quantiles_to_drop_per_net=1,
            ...                    bottom_cost_quantiles_to_drop_per_net=1)
            >>> groups = loss.param_groups(lr_actor=3e-4, lr_critic=3e-4, lr_alpha=3e-4,
            ...                            lr_lambda=1e-3)
            >>> [(g["name"], g["lr"]) for g in groups]
            [('actor', 0.0003), ('critic', 0.0003), ('lambda', 0.001), ('alpha', 0.0003)]
            >>> [g["name"] for g in loss.param_groups(lr_actor=3e-4, lr_critic=3e-4,
            ...                                       lr_alpha=3e-4, lr_lambda=1e-3,
            ...                                       lr_cost_critic=1e-3)]
            ['actor', 'critic', 'cost_critic', 'lambda', 'alpha']
            >>> optimisers = {g["name"]: torch.optim.Adam(g["params"], lr=g["lr"]) for g in groups}
        """
        for name, lr in (
            ("lr_actor", lr_actor),
            ("lr_critic", lr_critic),
            ("lr_alpha", lr_alpha),
            ("lr_lambda", lr_lambda),
            *((("lr_cost_critic", lr_cost_critic),) if lr_cost_critic is not None else ()),
        ):
            if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr < math.inf:
                raise ValueError(f"{name} must be a finite number > 0, got {lr!r}.")
        reward_critics = list(self.qvalue_network_params.values(True, True))
        cost_critics = list(self.cost_qvalue_network_params.values(True, True))
        if lr_cost_critic is None:
            critic_groups = [
                {"name": "critic", "params": reward_critics + cost_critics, "lr": lr_critic}
            ]
        else:
            critic_groups = [
                {"name": "critic", "params": reward_critics, "lr": lr_critic},
                {"name": "cost_critic", "params": cost_critics, "lr": lr_cost_critic},
            ]
        groups = [
            {
                "name": "actor",
                "params": list(self.actor_network_params.values(True, True)),
                "lr": lr_actor,
            },
            *critic_groups,
            {"name": "lambda", "params": [self.lagrange.param], "lr": lr_lambda},
        ]
        if isinstance(self.log_alpha, torch.nn.Parameter):  # a buffer with fixed_alpha
            groups.append({"name": "alpha", "params": [self.log_alpha], "lr": lr_alpha})
        return groups


def _rename_flat_multiplier_keys(state_dict, prefix, *_args) -> None:
    """Read checkpoints that kept λ at the loss's root (``lagrange_param``, ``lambda_max``)."""
    for old, new in (("lagrange_param", "lagrange.param"), ("lambda_max", "lagrange.lambda_max")):
        if prefix + old in state_dict and prefix + new not in state_dict:
            state_dict[prefix + new] = state_dict.pop(prefix + old)
