"""TQCCostLoss: reward and cost quantile critics with a CAL-style augmented-Lagrangian actor.

The class and its constructor; its parts live next to it, one concern a module: the argument
checks (``_tqc_cost_checks``), the tensordict keys (``_tqc_cost_keys``), the two critic
ensembles (``_tqc_cost_critics``), the per-term losses (``_tqc_cost_terms``) and the trainable
parameters and state (``_tqc_cost_params``).
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from torchrl.data import TensorSpec
from torchrl.objectives import TQCLoss

from coxq_torchrl.objectives._tqc_cost_checks import check_arguments
from coxq_torchrl.objectives._tqc_cost_critics import CriticEnsembles
from coxq_torchrl.objectives._tqc_cost_keys import CostLossKeys
from coxq_torchrl.objectives._tqc_cost_params import (
    CostLossParameters,
    _rename_flat_multiplier_keys,
)
from coxq_torchrl.objectives._tqc_cost_terms import CostLossTerms

__all__ = ["TQCCostLoss"]


class TQCCostLoss(CostLossKeys, CostLossTerms, CriticEnsembles, CostLossParameters, TQCLoss):
    r"""COX-Q's objective: TQC reward critics, TQC cost critics, SAC entropy and a multiplier.

    Implements docs/ALGORITHM.md ("Critics", "Actor, entropy, multiplier"), the objective of COX-Q
    (ICLR 2026, openreview EHs3tSukHC) built on TQC (Kuznetsov et al., 2020) and CAL's augmented
    Lagrangian (Wu et al., 2024). With ``N`` critics of ``M`` quantiles per signal:

    * **reward critics** ``Z_r``: the pooled, sorted atoms of the target critics at
      ``a' ~ π(·|s')`` minus the top ``k_r·N``; ``y = r + γ(1 − term)(atoms − α log π(a'|s'))``.
    * **cost critics** ``Z_c``: the same pool minus the *lowest* ``k_c·N`` atoms (so the cost is
      not under-estimated) and **no entropy term**: ``y = c + γ(1 − term)·atoms``.
    * both trained with the quantile Huber loss (κ = 1) of every quantile against every target
      atom, summed over critics, averaged over the batch.
    * **actor**: with ``ã ~ π(·|s)`` reparameterised and the buffer action ``a``,
      ``L_π = α log π(ã|s) − Q_r^mean(s,ã) + w·Q_c^CVaR(s,ã)``, the penalty weight
      ``w = sg(λ − min(c·(d − Q_c^CVaR(s,a)), λ)) = sg(max(0, λ + c·(Q_c^CVaR(s,a) − d)))``
      per sample (or from the batch-mean cost value).
    * **multiplier**: ``λ = exp(m)`` and ``L_λ = exp(m)·sg(d − mean Q_c^CVaR(s,a))`` (so λ grows
      while the estimated cost exceeds ``d``), or a linear ``λ`` clamped to ``[0, λ_max]``.
    * **entropy**: as TQC/SAC, ``L_α = −log α · sg(log π(ã|s) − |A|)``.

    Critics see detached parameters inside the actor loss, and the actor sees none of the critic
    losses, so all terms can be summed and stepped by separate optimisers (the script owns
    them, see :meth:`param_groups`, and the target update: ``SoftUpdate(loss, tau=...)`` finds
    both target ensembles).

    Per-term methods, each ``(loss, metadata)`` as TorchRL's ``SACLoss``:
    :meth:`compute_target` (``(y_r, y_c)``), :meth:`qvalue_loss`, :meth:`cost_qvalue_loss`,
    :meth:`actor_loss` (with the penalty), ``alpha_loss(log_prob)`` and
    :meth:`lagrangian_loss`; :meth:`forward` composes them without repeating a critic pass or
    the actor's draw. The multiplier is a :class:`LagrangeMultiplier`, ``loss.lagrange``.

    Required input entries (see :attr:`in_keys`): the actor's and critics' inputs at the root
    and under ``"next"``, ``"action"``, ``("next", "reward")``, ``("next", "cost")``,
    ``("next", "done")`` and ``("next", "terminated")``. A missing cost is a ``KeyError``.
    Termination stops bootstrapping; truncation does not.

    Outputs: ``loss_actor``, ``loss_qvalue``, ``loss_cost_qvalue``, ``loss_alpha``,
    ``loss_lagrangian`` and detached logging scalars ``alpha``, ``entropy``, ``lambda``,
    ``q_reward`` (mean reward Q at buffer actions), ``q_cost_cvar`` (cost CVaR at buffer
    actions), ``penalty_weight`` (mean ``w``).

    For the exploration module, :meth:`critic_quantiles` evaluates either ensemble with the
    loss's live (or target) parameters, and :attr:`multiplier`, :attr:`cost_limit`,
    :attr:`cvar_fraction` give the rest; the bounds themselves are
    :mod:`coxq_torchrl.functional.bounds`.

    Args:
        actor_network: a ``ProbabilisticActor`` with a ``TanhNormal`` distribution.
        qvalue_network: reward critic, ``(obs, action) → M`` quantiles under
            ``"state_action_value"``; copied ``num_qvalue_nets`` times (re-initialised).
        cost_qvalue_network: cost critic, same contract; ``num_cost_qvalue_nets`` copies.

    Keyword Args:
        cost_limit: ``d``, the limit on the Q scale (``>= 0``); see
            :func:`~coxq_torchrl.functional.episodic_to_q_limit`.
        num_qvalue_nets: reward critics ``N`` (default 5).
        num_cost_qvalue_nets: cost critics (default: ``num_qvalue_nets``).
        num_quantiles: quantiles per critic ``M`` (default 25); checked against what the
            critics output.
        top_quantiles_to_drop_per_net: ``k_r`` (default 2): ``k_r·N`` top pooled reward atoms
            are dropped.
        bottom_cost_quantiles_to_drop_per_net: ``k_c`` (default 5): ``k_c·N`` lowest pooled
            cost atoms are dropped.
        cvar_fraction: upper fraction of cost quantile slots in ``Q_c^CVaR`` (default 13/25).
        penalty_coef: CAL's convexity coefficient ``c`` (default 10).
        penalty_weight: ``"per_sample"`` (default) or ``"batch_mean"``.
        multiplier: ``"log"`` (default, ``λ = exp(m)``) or ``"linear"`` (clamped to
            ``[0, lambda_max]``).
        lambda_init: initial λ (default 1.0; ``> 0`` for ``"log"``, ``>= 0`` for ``"linear"``).
        lambda_max: upper clamp of the linear multiplier (default 100).
        log_lambda_min: lower clamp of ``m = log λ`` for ``"log"`` (default ``None``: none; the
            authors' driving code uses −7).
        cost_target_clamp: ``(lo, hi)``: clamp the bootstrapped cost atoms to ``[lo, hi]``
            before adding the step cost (default ``None``; the authors' driving code clamps to
            ``[0, 10]``).
        cost_target_action: ``"sample"`` (default: the same ``a' ~ π`` as the reward target) or
            ``"mean"`` (the deterministic ``tanh(μ(s'))``).
        kappa: Huber threshold κ (default 1).
        critic_loss_type: ``"quantile_huber"`` (default) or ``"mse"`` (one quantile against one
            atom: SAC's squared TD error, for point critics).
        actor_reward_reduction: the actor's reward value, ``"mean"`` (default, ``Q_r^mean``)
            or ``"min"`` (SAC: the smaller critic's mean).
        reward_atoms_to_drop, cost_atoms_to_drop: the number of pooled target atoms dropped,
            for truncations that are not a whole number per critic (SAC's min of two: 1);
            default ``k·N``. Exclusive with a non-zero per-net count.
        write_priority: write the per-sample TD error (reward plus cost critics', detached)
            into the input tensordict under ``tensor_keys.priority`` (``"td_error"``) in
            :meth:`forward`, for TorchRL's prioritized replay buffers (default ``False``). The
            buffer's importance weights (``priority_weight``) are not applied to the losses.
        alpha_init, min_alpha, max_alpha, fixed_alpha, target_entropy, action_spec: entropy
            temperature, as in :class:`~torchrl.objectives.SACLoss`.
        separate_losses: exclude parameters shared with the actor from the critic losses.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.
        deactivate_vmap: loop over critics instead of ``vmap`` (same values).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SoftUpdate
        >>> obs, act, m = 3, 2, 4
        >>> spec = Bounded(-1, 1, (act,))
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(nn.Sequential(nn.Linear(obs, 2 * act), NormalParamExtractor()),
        ...                      in_keys=["observation"], out_keys=["loc", "scale"]),
        ...     in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal)
        >>> def critic():
        ...     return ValueOperator(MLP(in_features=obs + act, out_features=m, num_cells=[8]),
        ...                          in_keys=["observation", "action"])
        >>> loss = TQCCostLoss(actor, critic(), critic(), cost_limit=2.5, num_qvalue_nets=2,
        ...                    num_quantiles=m, top_quantiles_to_drop_per_net=1,
        ...                    bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> updater = SoftUpdate(loss, tau=0.005)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(8, obs), "action": spec.rand((8,)),
        ...     "next": {"observation": torch.randn(8, obs), "reward": torch.randn(8, 1),
        ...              "cost": torch.ones(8, 1), "done": torch.zeros(8, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, batch_size=[8])
        >>> _ = torch.manual_seed(0)
        >>> out = loss(batch)
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_alpha', 'loss_cost_qvalue', 'loss_lagrangian', 'loss_qvalue']

        The same terms one at a time, on the same draws (``a'`` first, then ``ã``):

        >>> _ = torch.manual_seed(0)
        >>> target_r, target_c = loss.compute_target(batch)
        >>> target_r.shape, target_c.shape  # 2·4 pooled atoms, 2 dropped from each pool
        (torch.Size([8, 6]), torch.Size([8, 6]))
        >>> loss_actor, metadata = loss.actor_loss(batch)
        >>> torch.equal(loss_actor, out["loss_actor"]), sorted(metadata)
        (True, ['log_prob', 'penalty_weight'])
    """

    cost_qvalue_network: TensorDictModule
    cost_qvalue_network_params: TensorDictParams
    target_cost_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        cost_limit: float,
        num_qvalue_nets: int = 5,
        num_cost_qvalue_nets: int | None = None,
        num_quantiles: int = 25,
        top_quantiles_to_drop_per_net: int = 2,
        bottom_cost_quantiles_to_drop_per_net: int = 5,
        cvar_fraction: float = 13 / 25,
        penalty_coef: float = 10.0,
        penalty_weight: Literal["per_sample", "batch_mean"] = "per_sample",
        multiplier: Literal["log", "linear"] = "log",
        lambda_init: float = 1.0,
        lambda_max: float = 100.0,
        log_lambda_min: float | None = None,
        cost_target_clamp: tuple[float, float] | None = None,
        cost_target_action: Literal["sample", "mean"] = "sample",
        kappa: float = 1.0,
        critic_loss_type: Literal["quantile_huber", "mse"] = "quantile_huber",
        actor_reward_reduction: Literal["mean", "min"] = "mean",
        reward_atoms_to_drop: int | None = None,
        cost_atoms_to_drop: int | None = None,
        write_priority: bool = False,
        alpha_init: float = 1.0,
        min_alpha: float | None = None,
        max_alpha: float | None = None,
        fixed_alpha: bool = False,
        target_entropy: Literal["auto"] | float = "auto",
        action_spec: TensorSpec | None = None,
        separate_losses: bool = False,
        reduction: Literal["mean", "sum", "none"] = "mean",
        deactivate_vmap: bool = False,
    ) -> None:
        # Every check runs (and the multiplier is built) before the expensive critic copies.
        checked = check_arguments(
            cost_limit=cost_limit,
            num_qvalue_nets=num_qvalue_nets,
            num_cost_qvalue_nets=num_cost_qvalue_nets,
            num_quantiles=num_quantiles,
            top_quantiles_to_drop_per_net=top_quantiles_to_drop_per_net,
            bottom_cost_quantiles_to_drop_per_net=bottom_cost_quantiles_to_drop_per_net,
            reward_atoms_to_drop=reward_atoms_to_drop,
            cost_atoms_to_drop=cost_atoms_to_drop,
            cvar_fraction=cvar_fraction,
            penalty_coef=penalty_coef,
            penalty_weight=penalty_weight,
            multiplier=multiplier,
            lambda_init=lambda_init,
            lambda_max=lambda_max,
            log_lambda_min=log_lambda_min,
            cost_target_clamp=cost_target_clamp,
            cost_target_action=cost_target_action,
            kappa=kappa,
            critic_loss_type=critic_loss_type,
            actor_reward_reduction=actor_reward_reduction,
            write_priority=write_priority,
            reduction=reduction,
        )
        super().__init__(
            actor_network,
            qvalue_network,
            num_qvalue_nets=checked.num_qvalue_nets,
            top_quantiles_to_drop_per_net=top_quantiles_to_drop_per_net,
            alpha_init=alpha_init,
            min_alpha=min_alpha,
            max_alpha=max_alpha,
            action_spec=action_spec,
            fixed_alpha=fixed_alpha,
            target_entropy=target_entropy,
            delay_qvalue=True,
            separate_losses=separate_losses,
            reduction=reduction,
            deactivate_vmap=deactivate_vmap,
            use_prioritized_weights=False,
            scalar_output_mode="exclude" if reduction == "none" else None,
        )
        self._add_cost_ensemble(
            cost_qvalue_network,
            checked.num_cost_qvalue_nets,
            list(actor_network.parameters()) if separate_losses else None,
        )
        self._set_in_keys()
        self.num_quantiles = checked.num_quantiles
        self.bottom_cost_quantiles_to_drop_per_net = bottom_cost_quantiles_to_drop_per_net
        self._reward_drop = checked.reward_drop
        self._cost_drop = checked.cost_drop
        self.cvar_fraction = float(cvar_fraction)
        self.penalty_coef = float(penalty_coef)
        self.penalty_weight = penalty_weight
        self.cost_target_action = cost_target_action
        self.cost_target_clamp = checked.cost_target_clamp
        self.kappa = float(kappa)
        self.critic_loss_type: Literal["quantile_huber", "mse"] = critic_loss_type
        self.actor_reward_reduction: Literal["mean", "min"] = actor_reward_reduction
        self.write_priority = write_priority
        device = self.log_alpha.device
        self.register_buffer("_cost_limit", torch.tensor(float(cost_limit), device=device))
        self.lagrange = checked.lagrange.to(device)
        self._register_load_state_dict_pre_hook(_rename_flat_multiplier_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """All five losses and the logging scalars for one batch, from the per-term methods.

        One target computation, one pass of each online ensemble at the buffer actions and
        one actor draw serve every term. The input is not modified, except that with
        ``write_priority=True`` the per-sample TD error, reward plus cost critics', is written
        (detached) under ``tensor_keys.priority`` for a prioritized replay buffer.
        """
        target_r, target_c = self.compute_target(tensordict)
        loss_qvalue, meta_r = self.qvalue_loss(tensordict, target=target_r)
        loss_cost_qvalue, meta_c = self.cost_qvalue_loss(tensordict, target=target_c)
        cost_value = meta_c["cost_value"]
        loss_actor, meta_actor = self.actor_loss(tensordict, cost_value=cost_value)
        log_prob = meta_actor["log_prob"]
        loss_alpha = self._reduce(self.alpha_loss(log_prob))
        loss_lagrangian, meta_lambda = self.lagrangian_loss(tensordict, cost_value=cost_value)
        if self.write_priority:
            tensordict.set(self.tensor_keys.priority, meta_r["td_error"] + meta_c["td_error"])

        out = {
            "loss_actor": loss_actor,
            "loss_qvalue": loss_qvalue,
            "loss_cost_qvalue": loss_cost_qvalue,
            "loss_alpha": loss_alpha,
            "loss_lagrangian": loss_lagrangian,
        }
        if self.reduction == "none":
            return TensorDict(out, batch_size=tensordict.batch_size)
        out.update(
            alpha=self._alpha.detach(),
            entropy=-log_prob.mean(),
            **{"lambda": meta_lambda["lambda"]},
            q_reward=meta_r["q_value"].mean(),
            q_cost_cvar=cost_value.mean(),
            penalty_weight=meta_actor["penalty_weight"].mean(),
        )
        return TensorDict(out, batch_size=[])
