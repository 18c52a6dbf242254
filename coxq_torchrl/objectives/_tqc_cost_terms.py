"""The per-term losses of :class:`~coxq_torchrl.objectives.TQCCostLoss` (docs/ALGORITHM.md).

TorchRL's ``SACLoss`` convention: each term is a public method returning ``(loss, metadata)``,
and :meth:`~coxq_torchrl.objectives.TQCCostLoss.forward` composes them. The targets
(``compute_target``), the reward and cost critics' losses, the actor's augmented Lagrangian,
the multiplier's loss and the TD error a prioritized replay buffer reads. The hooks a variant
changes (CAL: the cost value and the cost critics' loss) are marked below.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.sac import compute_rsample_log_prob

from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.functional.bounds import cost_cvar, reward_mean
from coxq_torchrl.kernels.quantile import quantile_huber_loss, truncated_pooled_atoms

__all__ = ["CostLossTerms"]


class CostLossTerms:
    """Mixin of a TQC loss with cost critics: targets, per-term losses and their pieces."""

    # ---------------------------------------------------------------- targets
    def _bootstrap(self, next_td: TensorDictBase, tensordict: TensorDictBase) -> Tensor:
        """``γ^steps · (1 − terminated)``, shaped ``(*B, 1)``: truncation still bootstraps."""
        gamma = self.value_estimator.gamma
        terminated = next_td.get(self.tensor_keys.terminated)
        steps = tensordict.get(self.value_estimator.tensor_keys.steps_to_next_obs, None)
        discount = gamma if steps is None else gamma ** steps.to(gamma.dtype)
        return discount * (~terminated).to(gamma.dtype)

    def _reward_and_cost(self, next_td: TensorDictBase) -> tuple[Tensor, Tensor]:
        """The step's reward and cost; a missing or misshaped cost is an error, never zero."""
        cost_key = self.tensor_keys.cost
        cost = next_td.get(cost_key, None)
        if cost is None:
            raise missing_cost_error(("next", cost_key), "the loss's input tensordict")
        reward = next_td.get(self.tensor_keys.reward)
        if cost.shape != reward.shape:
            raise ValueError(
                f"('next', {cost_key!r}) has shape {tuple(cost.shape)} but the reward has "
                f"{tuple(reward.shape)}; the cost must be shaped like the reward (see "
                f"coxq_torchrl.transforms.CostSignal)."
            )
        return reward, cost

    def _next_action(self, next_td: TensorDictBase):
        """``(dist, a', log π(a'|s'))`` from the online actor at ``s'`` (call under no_grad)."""
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.to_module(self.actor_network),
        ):
            dist = self.actor_network.get_dist(next_td)
            next_action, next_log_prob = compute_rsample_log_prob(dist)
        return dist, next_action, next_log_prob

    def compute_target(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Reward and cost TD targets ``(y_r, y_c)``, shapes ``(*B, K_r)`` and ``(*B, K_c)``.

        One next action ``a' ~ π(·|s')`` for both (or its mean for the cost with
        ``cost_target_action="mean"``), the target ensembles, the truncated pools sorted
        ascending (docs/ALGORITHM.md, "Critics"). Computed without gradient.
        """
        next_td = tensordict.get("next").copy()  # the actor writes its distribution there
        reward, cost = self._reward_and_cost(next_td)
        with torch.no_grad():
            dist, next_action, next_log_prob = self._next_action(next_td)
            mean_action = None
            if self.cost_target_action == "mean":
                mean_action = dist.deterministic_sample
            actor_in = next_td.select(*self.qvalue_network.in_keys, strict=False)
            q_r = self._quantiles(
                actor_in.set(self.tensor_keys.action, next_action),
                self.target_qvalue_network_params,
                "reward",
            )
            cost_in = next_td.select(*self.cost_qvalue_network.in_keys, strict=False)
            cost_in.set(
                self.tensor_keys.action, next_action if mean_action is None else mean_action
            )
            q_c = self._quantiles(cost_in, self.target_cost_qvalue_network_params, "cost")
            atoms_r = truncated_pooled_atoms(q_r, self._reward_drop, "top")
            atoms_c = truncated_pooled_atoms(q_c, self._cost_drop, "bottom")
            if self.cost_target_clamp is not None:
                # Clamping keeps the atoms sorted (a monotone map).
                atoms_c = atoms_c.clamp(*self.cost_target_clamp)
            # log π is one number per sample, so subtracting it keeps the atoms sorted.
            next_value_r = atoms_r - self._alpha * next_log_prob.unsqueeze(-1)
            bootstrap = self._bootstrap(next_td, tensordict)
            target_r = reward + bootstrap * next_value_r
            target_c = cost + bootstrap * atoms_c
        return target_r, target_c

    # ------------------------------------------------------------ per-term API
    def qvalue_loss(
        self, tensordict: TensorDictBase, *, target: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The reward critics' loss at the buffer actions, and its metadata.

        Args:
            tensordict: the batch (see :attr:`in_keys`).
            target: the reward target from :meth:`compute_target`; computed if not given.

        Returns:
            ``(loss, {"td_error": (*B,), "q_value": (*B,)})``: the loss reduced as
            ``reduction``; the detached per-sample TD error (see ``write_priority``) and mean
            reward value ``Q_r(s, a)``.
        """
        if target is None:
            target = self.compute_target(tensordict)[0]
        q = self._buffer_quantiles(tensordict, "reward")
        loss = self._critic_loss(q, target).sum(0)
        q = q.detach()
        metadata = {"td_error": self._td_error(q, target), "q_value": reward_mean(q)}
        return self._reduce(loss), metadata

    qvalue_v2_loss = qvalue_loss  # TorchRL's SAC/TQC name for the same term

    def cost_qvalue_loss(
        self, tensordict: TensorDictBase, *, target: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The cost critics' loss at the buffer actions, and its metadata.

        Args:
            tensordict: the batch (see :attr:`in_keys`).
            target: the cost target from :meth:`compute_target`; computed if not given.

        Returns:
            ``(loss, {"td_error": (*B,), "cost_value": (*B,)})``: ``cost_value`` is the
            constraint's detached cost value at the buffer actions (``Q_c^CVaR(s, a)``), what
            :meth:`actor_loss` and :meth:`lagrangian_loss` accept to skip a critic pass.
        """
        if target is None:
            target = self.compute_target(tensordict)[1]
        q = self._buffer_quantiles(tensordict, "cost")
        loss = self._cost_critic_loss(q, target)
        q = q.detach()
        metadata = {"td_error": self._td_error(q, target), "cost_value": self._cost_value(q)}
        return self._reduce(loss), metadata

    def actor_loss(
        self, tensordict: TensorDictBase, *, cost_value: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The actor's augmented-Lagrangian loss ``α log π − Q_r + w · Q_c`` at ``ã ~ π(·|s)``.

        The penalty weight ``w`` (see the class docstring) reads the cost value at the
        buffer actions; the critics are evaluated with detached parameters, so only the actor
        receives gradients.

        Args:
            tensordict: the batch (see :attr:`in_keys`); not modified.
            cost_value: ``Q_c(s, a)`` at the buffer actions, as :meth:`cost_qvalue_loss`'s
                metadata gives it; computed (one cost critic pass) if not given.

        Returns:
            ``(loss, {"log_prob": (*B,), "penalty_weight": (*B,)})``, both detached; feed
            ``log_prob`` to :meth:`alpha_loss`.
        """
        if cost_value is None:
            cost_value = self._buffer_cost_value(tensordict)
        tensordict = tensordict.copy()  # the actor writes its distribution parameters
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.to_module(self.actor_network),
        ):
            dist = self.actor_network.get_dist(tensordict)
            new_action, log_prob = compute_rsample_log_prob(dist)
        value_r = self._actor_reward_value(
            self.critic_quantiles(tensordict, new_action, signal="reward")
        )
        value_c = self._cost_value(self.critic_quantiles(tensordict, new_action, signal="cost"))
        weight = self._penalty_weight(cost_value, self.multiplier)
        if log_prob.shape != value_r.shape:
            raise ValueError(
                f"actor log-prob shape {tuple(log_prob.shape)} does not match the critic "
                f"value shape {tuple(value_r.shape)}; the critics must output "
                f"(*batch, num_quantiles={self.num_quantiles})."
            )
        loss = self._alpha * log_prob - value_r + weight * value_c
        return self._reduce(loss), {"log_prob": log_prob.detach(), "penalty_weight": weight}

    def lagrangian_loss(
        self, tensordict: TensorDictBase, *, cost_value: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The multiplier's loss ``f(m) · sg(d − Q_c(s, a))`` (see :class:`LagrangeMultiplier`).

        Args:
            tensordict: the batch; only the cost critic's inputs are read.
            cost_value: ``Q_c(s, a)`` at the buffer actions (:meth:`cost_qvalue_loss`'s
                metadata); computed if not given.

        Returns:
            ``(loss, {"lambda": λ})``, λ detached (read, so projected, first).
        """
        lam = self.multiplier
        if cost_value is None:
            cost_value = self._buffer_cost_value(tensordict)
        loss = self.lagrange.loss(cost_value, self._cost_limit)
        return self._reduce(loss), {"lambda": lam}

    def _penalty_weight(self, cost_value: Tensor, lam: Tensor) -> Tensor:
        """``max(0, λ + c·(Q_c(s, a) − d))``, per sample or from the batch mean (detached)."""
        q = cost_value if self.penalty_weight == "per_sample" else cost_value.mean()
        weight = (lam + self.penalty_coef * (q - self._cost_limit)).clamp_min(0.0)
        return weight.expand_as(cost_value).detach()

    # ------------------------------------------------ what variants change (CAL)
    def _cost_value(self, q_NBM: Tensor) -> Tensor:
        """The constraint's cost value of an ensemble output, ``(*B,)``: here ``Q_c^CVaR``."""
        return cost_cvar(q_NBM, self.cvar_fraction)

    def _cost_critic_loss(self, pred_NBM: Tensor, target: Tensor) -> Tensor:
        """Per-sample cost critic loss, summed over the ensemble."""
        return self._critic_loss(pred_NBM, target).sum(0)

    def _actor_reward_value(self, q_NBM: Tensor) -> Tensor:
        if self.actor_reward_reduction == "min":  # SAC: the smaller critic's mean
            return q_NBM.mean(-1).min(0).values
        return reward_mean(q_NBM)

    # ---------------------------------------------------------------- pieces
    def _critic_loss(self, pred_NBM: Tensor, target_BK: Tensor) -> Tensor:
        if self.critic_loss_type == "mse":
            # One quantile against one atom: the SAC mean-squared TD error.
            return (target_BK.unsqueeze(0) - pred_NBM).pow(2).mean(dim=(-1,))
        return quantile_huber_loss(pred_NBM, target_BK, self.kappa, targets_sorted=True)

    def _reduce(self, loss: Tensor) -> Tensor:
        if self.reduction == "mean":
            return loss.mean()
        if self.reduction == "sum":
            return loss.sum()
        return loss

    @staticmethod
    def _td_error(pred_NBM: Tensor, target: Tensor) -> Tensor:
        """``|mean y − mean Z_n|`` per sample, the largest over critics ``n`` (detached).

        With point critics this is SAC's ``|Q_n − y|`` maximum; for quantile critics it compares
        the means of the prediction and of the target atoms. ``target`` is ``(*B, K)`` or,
        one per critic, ``(N, *B, K)``.
        """
        with torch.no_grad():
            return (target.mean(-1) - pred_NBM.mean(-1)).abs().max(0).values
