"""TQCCostLoss: reward and cost quantile critics with a CAL-style augmented-Lagrangian actor.

One class over TorchRL's ``TQCLoss``, laid out as TorchRL's losses are: the tensordict keys,
the constructor, the multiplier and optimiser groups, the critic ensembles, the targets (through
the value estimator), the per-term losses and :meth:`TQCCostLoss.forward`. The argument checks
it shares with :class:`~coxq_torchrl.objectives.SACLagLoss` and
:class:`~coxq_torchrl.objectives.CALLoss` are in ``_tqc_cost_checks``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import TQCLoss
from torchrl.objectives.sac import compute_rsample_log_prob

from coxq_torchrl._compat import vmap_func
from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.functional.bounds import cost_cvar, reward_mean
from coxq_torchrl.kernels.quantile import quantile_huber_loss, truncated_pooled_atoms
from coxq_torchrl.kernels.stacked_mlp import stacked_mlp_plan
from coxq_torchrl.kernels.switch import enabled as kernels_enabled
from coxq_torchrl.limits import rejects_cost_limit
from coxq_torchrl.modules.critic_source import CriticEnsemble
from coxq_torchrl.objectives._tqc_cost_checks import check_arguments

__all__ = ["TQCCostLoss"]

Signal = Literal["reward", "cost"]


class TQCCostLoss(TQCLoss):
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

    Importance weights, as TorchRL's losses apply them: where the batch carries
    ``tensor_keys.priority_weight`` (``"priority_weight"``, what TorchRL's prioritized replay
    buffers write into a sample), every term is reduced by ``LossModule._reduce_loss`` as a
    weighted mean ``Σ w_i l_i / Σ w_i`` (``reduction="sum"``: ``Σ w_i l_i``; ``"none"``:
    ``w_i l_i``): both critic losses, the actor, α and λ. Without the entry the reduction is
    the plain mean; ``loss.use_prioritized_weights = False`` ignores the entry. (The batch-mean
    penalty weight and the logged scalars stay unweighted means.) The input masks TorchRL's
    reduction honours (``("collector", "mask")``, ``"shifted_valid"``) apply too.

    Outputs: ``loss_actor``, ``loss_qvalue``, ``loss_cost_qvalue``, ``loss_alpha``,
    ``loss_lagrangian`` and detached logging scalars ``alpha``, ``entropy``, ``lambda``,
    ``q_reward`` (mean reward Q at buffer actions), ``q_cost_cvar`` (cost CVaR at buffer
    actions), ``penalty_weight`` (mean ``w``).

    For the exploration module, :meth:`critic_quantiles` evaluates either ensemble with the
    loss's live (or target) parameters, and :attr:`multiplier`, :attr:`q_cost_limit`,
    :attr:`cvar_fraction` give the rest; the bounds themselves are
    :mod:`coxq_torchrl.functional.bounds`.

    Args:
        actor_network: a ``ProbabilisticActor`` with a ``TanhNormal`` distribution.
        qvalue_network: reward critic, ``(obs, action) → M`` quantiles under
            ``"state_action_value"``; copied ``num_qvalue_nets`` times (re-initialised).
        cost_qvalue_network: cost critic, same contract; ``num_cost_qvalue_nets`` copies.

    Keyword Args:
        q_cost_limit: ``d``, the limit on the Q scale (``>= 0``), not the episodic limit
            ``D``: :func:`~coxq_torchrl.functional.episodic_to_q_limit` converts ``D``, and
            ``get_task(name).q_cost_limit`` is a registered task's ``d``. The old name
            ``cost_limit=`` raises :class:`~coxq_torchrl.limits.RenamedKeywordError`.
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
            :meth:`forward`, for TorchRL's prioritized replay buffers (default ``False``).
        alpha_init, min_alpha, max_alpha, fixed_alpha, target_entropy, action_spec: entropy
            temperature, as in :class:`~torchrl.objectives.SACLoss`.
        separate_losses: exclude parameters shared with the actor from the critic losses.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.
        deactivate_vmap: loop over critics instead of ``vmap`` (same values).

    The critics run as batched matrix products (one autograd node for ReLU MLPs) and the
    quantile Huber loss in closed form, the hand-written kernels of
    :mod:`coxq_torchrl.kernels`; ``coxq_torchrl.kernels.set_enabled(False)`` (or
    ``COXQ_TORCHRL_KERNELS=0``) runs TorchRL's ``vmap``, ``torch.sort`` and the pairwise loss
    through autograd instead, with the same values to float32 rounding.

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
        >>> loss = TQCCostLoss(actor, critic(), critic(), q_cost_limit=2.5, num_qvalue_nets=2,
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

        COX exploration reads the loss's live critics and λ (through :meth:`critic_quantiles`
        and :meth:`critic_ensembles`):

        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from coxq_torchrl.modules import COXExplorationModule
        >>> policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
        >>> with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        ...     explored = policy(batch.select("observation"))
        >>> explored["action"].shape, bool((explored["cox", "shift_norm"] <= 1.0 + 1e-5).all())
        (torch.Size([8, 2]), True)
    """

    @dataclass
    class _AcceptedKeys(TQCLoss._AcceptedKeys):
        """Tensordict keys of the loss; set with ``loss.set_keys(name=key)``.

        Adds to SAC/TQC's keys:

        Attributes:
            cost (NestedKey): the per-step cost under ``"next"``. Defaults to ``"cost"``.
        """

        cost: NestedKey = "cost"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    cost_qvalue_network: TensorDictModule
    cost_qvalue_network_params: TensorDictParams
    target_cost_qvalue_network_params: TensorDictParams

    @rejects_cost_limit("q_cost_limit")
    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        q_cost_limit: float,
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
            q_cost_limit=q_cost_limit,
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
            use_prioritized_weights="auto",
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
        self.register_buffer("_q_cost_limit", torch.tensor(float(q_cost_limit), device=device))
        self.lagrange = checked.lagrange.to(device)

    # ------------------------------------------------------------------ keys
    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        # Flatten ("next", ("agent", "cost")) into ("next", "agent", "cost").
        keys = {unravel_key(k) for k in self._in_keys}
        keys.add(unravel_key(("next", self.tensor_keys.cost)))
        # SACLoss's constructor sets keys before the cost critic exists.
        if "cost_qvalue_network" in self._modules:
            keys.update(unravel_key(k) for k in self.cost_qvalue_network.in_keys)
        self._in_keys = sorted(keys, key=str)

    @property
    def out_keys(self) -> list[str]:
        if self._out_keys is None:
            self._out_keys = [
                "loss_actor",
                "loss_qvalue",
                "loss_cost_qvalue",
                "loss_alpha",
                "loss_lagrangian",
                "alpha",
                "entropy",
                "lambda",
                "q_reward",
                "q_cost_cvar",
                "penalty_weight",
            ]
        return self._out_keys

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    # ------------------------------------------------- multiplier and optimisers
    @property
    def q_cost_limit(self) -> Tensor:
        """``d``, the cost limit on the Q scale (a 0-dim buffer)."""
        return self._q_cost_limit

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
            ...                    make_quantile_critic(3, 2, 4, num_cells=[8]), q_cost_limit=1.0,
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

    # -------------------------------------------------------------- critics
    def _add_cost_ensemble(
        self,
        cost_qvalue_network: TensorDictModule,
        num_cost_qvalue_nets: int,
        compare_against: list[torch.nn.Parameter] | None,
    ) -> None:
        """Copy the cost critic (and its target) ``num_cost_qvalue_nets`` times, as TorchRL
        copies the reward critic, and plan both ensembles' forward passes."""
        self.convert_to_functional(
            cost_qvalue_network,
            "cost_qvalue_network",
            num_cost_qvalue_nets,
            create_target_params=True,
            compare_against=compare_against,
        )
        self._make_cost_vmap()
        self.num_cost_qvalue_nets = num_cost_qvalue_nets
        # Standard MLP critics skip vmap's per-call overhead (same function; see
        # coxq_torchrl.kernels.stacked_mlp).
        self._plans = {
            "reward": None
            if self.deactivate_vmap
            else stacked_mlp_plan(self.qvalue_network, self.qvalue_network_params),
            "cost": None
            if self.deactivate_vmap
            else stacked_mlp_plan(self.cost_qvalue_network, self.cost_qvalue_network_params),
        }

    def _make_cost_vmap(self) -> None:
        self._vmap_cost_qnetworkN0 = vmap_func(
            self.cost_qvalue_network,
            (None, 0),
            randomness=self.vmap_randomness,
            pseudo_vmap=self.deactivate_vmap,
        )

    # vmap'd critics are closures, which pickle cannot carry to collector worker processes;
    # they are rebuilt from the (picklable) modules on arrival.
    _VMAP_ATTRS = ("_vmap_qnetworkN0", "_vmap_cost_qnetworkN0")

    def __getstate__(self) -> dict:
        state = dict(super().__getstate__())
        for name in self._VMAP_ATTRS:
            state.pop(name, None)
        state.pop("_cache", None)
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._make_vmap()
        self._make_cost_vmap()

    def critic_quantiles(
        self,
        tensordict: TensorDictBase,
        action: Tensor | None = None,
        *,
        signal: Signal,
        params: Literal["online", "target"] = "online",
        detach_params: bool = True,
    ) -> Tensor:
        """Quantiles of one critic ensemble, shape ``(N, *B, M)``, with the loss's parameters.

        Args:
            tensordict: holds the critic's non-action inputs (e.g. ``"observation"``).
            action: the action to evaluate; defaults to the tensordict's action entry.
            signal: ``"reward"`` or ``"cost"``.
            params: ``"online"`` (live parameters) or ``"target"``.
            detach_params: cut the graph to the parameters (gradients still flow to
                ``action``, which is what the exploration module differentiates).
        """
        if signal not in ("reward", "cost"):
            raise ValueError(f"signal must be 'reward' or 'cost', got {signal!r}.")
        if params not in ("online", "target"):
            raise ValueError(f"params must be 'online' or 'target', got {params!r}.")
        network = self.qvalue_network if signal == "reward" else self.cost_qvalue_network
        td = tensordict.select(*network.in_keys, strict=False)
        if action is not None:
            td.set(self.tensor_keys.action, action)
        prefix = "" if params == "online" else "target_"
        name = "qvalue_network" if signal == "reward" else "cost_qvalue_network"
        p = getattr(self, f"{prefix}{name}_params")
        plan = self._plan(signal)
        if plan is not None:
            return self._check_quantiles(plan(td, p, detach=detach_params), td, signal)
        if detach_params:
            p = p.detach()
        return self._quantiles(td, p, signal)

    def critic_ensembles(self) -> tuple[CriticEnsemble, CriticEnsemble] | None:
        """The reward and cost ensembles (module, live stacked parameters, action key), for
        the exploration module's hand-written gradients
        (:class:`~coxq_torchrl.modules.ExplorationCriticEnsembles`); ``None`` with
        ``deactivate_vmap=True``, where the critics are evaluated one by one."""
        if self.deactivate_vmap:
            return None
        action = self.tensor_keys.action
        return (
            CriticEnsemble(self.qvalue_network, self.qvalue_network_params, action),
            CriticEnsemble(self.cost_qvalue_network, self.cost_qvalue_network_params, action),
        )

    def _plan(self, signal: Signal):
        """The ensemble's stacked-MLP plan, or ``None``: TorchRL's ``vmap`` (critics that are
        not plain MLPs, ``deactivate_vmap=True``, or the kernels switched off)."""
        return self._plans[signal] if kernels_enabled() else None

    def _quantiles(self, td: TensorDictBase, params, signal: Signal) -> Tensor:
        plan = self._plan(signal)
        if plan is not None:
            q = plan(td, params)
        else:
            vmapped = (
                self._vmap_qnetworkN0 if signal == "reward" else self._vmap_cost_qnetworkN0
            )
            q = vmapped(td, params).get(self.tensor_keys.state_action_value)
        return self._check_quantiles(q, td, signal)

    def _check_quantiles(self, q: Tensor, td: TensorDictBase, signal: Signal) -> Tensor:
        expected = (*td.batch_size, self.num_quantiles)
        if q.shape[1:] != expected:
            raise ValueError(
                f"the {signal} critic outputs shape {tuple(q.shape[1:])} per network but the "
                f"loss expects {expected} (batch {tuple(td.batch_size)}, "
                f"num_quantiles={self.num_quantiles}); set num_quantiles to the critic's "
                f"output size."
            )
        return q

    def _buffer_quantiles(self, tensordict: TensorDictBase, signal: Signal) -> Tensor:
        """One ensemble at the buffer actions with live parameters, ``(N, *B, M)``."""
        if signal == "reward":
            network, params = self.qvalue_network, self.qvalue_network_params
        else:
            network, params = self.cost_qvalue_network, self.cost_qvalue_network_params
        return self._quantiles(
            tensordict.select(*network.in_keys, strict=False), params, signal
        )

    def _buffer_cost_value(self, tensordict: TensorDictBase) -> Tensor:
        """``Q_c(s, a)`` at the buffer actions (no gradient), for a term called on its own."""
        with torch.no_grad():
            return self._cost_value(self._buffer_quantiles(tensordict, "cost"))

    # ---------------------------------------------------------------- targets
    def _value_target(
        self,
        tensordict: TensorDictBase,
        next_td: TensorDictBase,
        step_value: Tensor,
        next_value: Tensor,
    ) -> Tensor:
        """``step_value + γ^k (1 − terminated) · next_value`` per atom, from the value estimator.

        As TorchRL's ``TQCLoss.compute_target``: TD(0) (the one estimator the loss supports)
        checks shapes strictly, so the step's reward or cost ``(*B, 1)``, the termination flag
        and the step count ``k`` (``steps_to_next_obs``, when present) are expanded to
        ``next_value``'s ``(*B, K)``, one entry per atom. Truncation still bootstraps.
        """
        estimator = self.value_estimator
        keys = estimator.tensor_keys
        shape = next_value.shape

        def per_atom(value: Tensor) -> Tensor:
            while value.ndim < len(shape):
                value = value.unsqueeze(-1)
            return value.expand(shape)

        entries = {
            unravel_key(("next", keys.reward)): per_atom(step_value),
            unravel_key(("next", keys.terminated)): per_atom(
                next_td.get(self.tensor_keys.terminated)
            ),
        }
        steps = tensordict.get(keys.steps_to_next_obs, None)
        if steps is not None:
            entries[keys.steps_to_next_obs] = per_atom(steps)
        return estimator.value_estimate(TensorDict(entries, batch_size=[]), next_value=next_value)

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
            target_r = self._value_target(tensordict, next_td, reward, next_value_r)
            target_c = self._value_target(tensordict, next_td, cost, atoms_c)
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
        return self._reduce_weighted(loss, tensordict), metadata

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
        return self._reduce_weighted(loss, tensordict), metadata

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
        batch = tensordict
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
        metadata = {"log_prob": log_prob.detach(), "penalty_weight": weight}
        return self._reduce_weighted(loss, batch), metadata

    def lagrangian_loss(
        self, tensordict: TensorDictBase, *, cost_value: Tensor | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """The multiplier's loss ``f(m) · sg(d − Q_c(s, a))`` (see :class:`LagrangeMultiplier`).

        Args:
            tensordict: the batch; only the cost critic's inputs (and priority weights) are read.
            cost_value: ``Q_c(s, a)`` at the buffer actions (:meth:`cost_qvalue_loss`'s
                metadata); computed if not given.

        Returns:
            ``(loss, {"lambda": λ})``, λ detached (read, so projected, first).
        """
        lam = self.multiplier
        if cost_value is None:
            cost_value = self._buffer_cost_value(tensordict)
        loss = self.lagrange.loss(cost_value, self._q_cost_limit)
        return self._reduce_weighted(loss, tensordict), {"lambda": lam}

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
        loss_alpha = self._reduce_weighted(self.alpha_loss(log_prob), tensordict)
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

    def _penalty_weight(self, cost_value: Tensor, lam: Tensor) -> Tensor:
        """``max(0, λ + c·(Q_c(s, a) − d))``, per sample or from the batch mean (detached)."""
        q = cost_value if self.penalty_weight == "per_sample" else cost_value.mean()
        weight = (lam + self.penalty_coef * (q - self._q_cost_limit)).clamp_min(0.0)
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

    def _reduce_weighted(self, loss: Tensor, tensordict: TensorDictBase) -> Tensor:
        """``loss`` (per sample) reduced as ``reduction``, weighted by the batch's priority
        weights where it carries them (TorchRL's ``_reduce_loss``; see the class docstring)."""
        weights = self._maybe_get_priority_weight(tensordict)
        return self._reduce_loss(loss, tensordict=tensordict, weights=weights)

    @staticmethod
    def _td_error(pred_NBM: Tensor, target: Tensor) -> Tensor:
        """``|mean y − mean Z_n|`` per sample, the largest over critics ``n`` (detached).

        With point critics this is SAC's ``|Q_n − y|`` maximum; for quantile critics it compares
        the means of the prediction and of the target atoms. ``target`` is ``(*B, K)`` or,
        one per critic, ``(N, *B, K)``.
        """
        with torch.no_grad():
            return (target.mean(-1) - pred_NBM.mean(-1)).abs().max(0).values
