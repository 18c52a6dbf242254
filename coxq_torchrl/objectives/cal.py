"""CALLoss: SAC with a cost-critic ensemble, its upper confidence bound, and the augmented
Lagrangian actor of CAL (Wu et al., ICLR 2024, "Off-Policy Primal-Dual Safe RL")."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from torch import Tensor

from coxq_torchrl.limits import rejects_cost_limit
from coxq_torchrl.objectives._tqc_cost_checks import SAC_POINT_CRITICS, positive_int, reject_fixed
from coxq_torchrl.objectives.tqc_cost import TQCCostLoss

__all__ = ["CALLoss", "cost_upper_bound"]


def cost_upper_bound(q_NBM: Tensor, k: float) -> Tensor:
    """CAL's conservative cost value ``Q_c^UCB = mean_n Q_n + k · std_n Q_n``.

    ``Q_n`` is critic ``n``'s value (its quantile mean; CAL's critics are point critics, ``M = 1``).
    The spread is the *sample* standard deviation over the ensemble (``correction=1``, as
    ``torch.std_mean`` in the CAL authors' code), and zero for a single critic.

    Examples:
        >>> import torch
        >>> q = torch.tensor([[[1.0]], [[3.0]]])  # two critics: mean 2, sample std sqrt(2)
        >>> cost_upper_bound(q, k=0.5)  # 2 + 0.5 * sqrt(2)
        tensor([2.7071])
    """
    m_NB = q_NBM.mean(dim=-1)
    mean = m_NB.mean(dim=0)
    if m_NB.shape[0] == 1:
        return mean
    return mean + k * m_NB.std(dim=0, correction=1)


class CALLoss(TQCCostLoss):
    r"""CAL: two reward critics, an ensemble of cost critics and the augmented-Lagrangian actor.

    The conservative augmented Lagrangian of Wu et al. (ICLR 2024, openreview vy42bYs1Wo),
    assembled from :class:`TQCCostLoss`'s parts with point critics (``num_quantiles=1``):

    * **reward critics**: two, SAC's clipped double-Q target
      ``y_r = r + γ(1 − term)(min_i Q̄_r,i(s', a') − α log π(a'|s'))``, squared error summed
      over the two critics.
    * **cost critics**: ``E`` critics, each regressing *its own* target critic,
      ``y_c,j = c + γ(1 − term) Q̄_c,j(s', a')`` (no entropy term, no pooling across the
      ensemble), squared error averaged over the ensemble as ``F.mse_loss`` does in CAL's code.
    * **conservative cost value**: ``Q_c^UCB = mean_j Q_c,j + k · std_j Q_c,j``,
      see :func:`cost_upper_bound`.
    * **actor** (CAL's convexified Lagrangian): with ``ã ~ π(·|s)`` reparameterised and the
      buffer action ``a``,
      ``L_π = α log π(ã|s) − min_i Q_r,i(s, ã) + w · Q_c^UCB(s, ã)`` with
      ``w = sg(λ − min(c · mean_B(d − Q_c^UCB(s, a)), λ))``, that is
      ``w = max(0, λ + c·(mean_B Q_c^UCB(s, a) − d))``
      (``penalty_weight="batch_mean"``, the authors' form; ``"per_sample"`` is available).
    * **multiplier**: ``λ = exp(m)``, ``L_λ = λ · sg(d − mean_B Q_c^UCB(s, a))``.
    * **entropy**: TorchRL's SAC temperature loss.

    Outputs and per-term methods are those of :class:`TQCCostLoss`; the cost value they use
    (``q_cost_cvar``, ``cost_value`` in :meth:`cost_qvalue_loss`'s metadata, the penalty and
    :meth:`lagrangian_loss`) is here ``Q_c^UCB``, and :meth:`compute_target` returns the
    per-critic cost targets ``(E, *B, 1)``.

    Args:
        actor_network: a ``ProbabilisticActor`` with a ``TanhNormal`` distribution.
        qvalue_network: reward critic, ``(obs, action) → 1`` value under
            ``"state_action_value"``; copied twice.
        cost_qvalue_network: cost critic, same contract; copied ``num_cost_qvalue_nets`` times.

    Keyword Args:
        q_cost_limit: ``d`` on the Q scale (``>= 0``).
        num_cost_qvalue_nets: ``E``, the cost ensemble size (default 4, CAL's Safety-Gym value;
            8 for its MuJoCo tasks).
        ucb_k: ``k``, the conservatism of ``Q_c^UCB`` (default 0.5, ``>= 0``).
        penalty_coef: ``c``, the convexity coefficient (default 10).
        penalty_weight: ``"batch_mean"`` (default, CAL) or ``"per_sample"``.
        lambda_init: initial λ (default 0.6931, CAL's ``log_lam = log(0.6931)``).
        **kwargs: the remaining keyword arguments of :class:`TQCCostLoss` except the
            critic-shape ones, which are fixed.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
        >>> critic = lambda: make_quantile_critic(3, 2, 1, num_cells=[8])  # point critics
        >>> loss = CALLoss(actor, critic(), critic(), q_cost_limit=2.5, num_cost_qvalue_nets=4)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(8, 3), "action": torch.rand(8, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(8, 3), "reward": torch.randn(8, 1),
        ...              "cost": torch.ones(8, 1), "done": torch.zeros(8, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, batch_size=[8])
        >>> out = loss(batch)
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> loss.num_qvalue_nets, loss.num_cost_qvalue_nets, loss.critic_loss_type
        (2, 4, 'mse')
    """

    @rejects_cost_limit("q_cost_limit")
    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        q_cost_limit: float,
        num_cost_qvalue_nets: int = 4,
        ucb_k: float = 0.5,
        penalty_coef: float = 10.0,
        penalty_weight: str = "batch_mean",
        lambda_init: float = 0.6931,
        **kwargs,
    ) -> None:
        # And the cost-target options: CAL's own target (each cost critic against its own
        # target critic at a' ~ π) reads none of them.
        fixed = {*SAC_POINT_CRITICS, "kappa", "cost_target_action", "cost_atoms_to_drop"}
        reject_fixed(
            "CALLoss", fixed, kwargs, "two reward critics, an ensemble of point cost critics"
        )
        positive_int("num_cost_qvalue_nets", num_cost_qvalue_nets)
        if isinstance(ucb_k, bool) or not isinstance(ucb_k, (int, float)) or not ucb_k >= 0:
            raise ValueError(f"ucb_k must be a number >= 0, got {ucb_k!r}.")
        super().__init__(
            actor_network,
            qvalue_network,
            cost_qvalue_network,
            q_cost_limit=q_cost_limit,
            **SAC_POINT_CRITICS,
            num_cost_qvalue_nets=num_cost_qvalue_nets,
            penalty_coef=penalty_coef,
            penalty_weight=penalty_weight,
            lambda_init=lambda_init,
            **kwargs,
        )
        self.ucb_k = float(ucb_k)

    def compute_target(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Reward target ``(*B, 1)`` and per-critic cost targets ``(E, *B, 1)`` (no gradient)."""
        next_td = tensordict.get("next").copy()  # the actor writes its distribution there
        reward, cost = self._reward_and_cost(next_td)
        with torch.no_grad():
            _, next_action, next_log_prob = self._next_action(next_td)
            reward_in = next_td.select(*self.qvalue_network.in_keys, strict=False)
            reward_in.set(self.tensor_keys.action, next_action)
            q_r = self._quantiles(reward_in, self.target_qvalue_network_params, "reward")
            cost_in = next_td.select(*self.cost_qvalue_network.in_keys, strict=False)
            cost_in.set(self.tensor_keys.action, next_action)
            q_c = self._quantiles(cost_in, self.target_cost_qvalue_network_params, "cost")
            next_value_r = q_r.min(dim=0).values - self._alpha * next_log_prob.unsqueeze(-1)
            target_r = self._value_target(tensordict, next_td, reward, next_value_r)
            # Every cost critic's own atoms side by side, (*B, E·M), then back to (E, *B, M).
            e, m = q_c.shape[0], q_c.shape[-1]
            pooled = self._value_target(tensordict, next_td, cost, q_c.movedim(0, -2).flatten(-2))
            target_c = pooled.unflatten(-1, (e, m)).movedim(-2, 0).contiguous()
        return target_r, target_c

    def _cost_value(self, q_NBM: Tensor) -> Tensor:
        """``Q_c^UCB``, the constraint's cost value for the penalty, actor and multiplier."""
        return cost_upper_bound(q_NBM, self.ucb_k)

    def _cost_critic_loss(self, pred_NBM: Tensor, target: Tensor) -> Tensor:
        """Each cost critic against its own target, averaged over the ensemble (CAL's code)."""
        return (target - pred_NBM).pow(2).mean(-1).mean(0)
